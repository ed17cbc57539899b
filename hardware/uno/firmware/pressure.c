/* Pressure control: see pressure.h. */
#include "pressure.h"

#include <avr/io.h>
#include <math.h>
#include <util/atomic.h>

#include "pins.h"
#include "steppers.h"

#define DT_S (1.0f / CONTROL_HZ)
#define ADC_COUNTS 1024.0f
#define ZERO_COUNTS ((float)(RIG_SENSOR_ZERO_FRACTION * ADC_COUNTS))
#define COUNTS_PER_KPA ((float)(RIG_SENSOR_FRACTION_PER_KPA * ADC_COUNTS))

/* One chamber's loop state, as hardware.plant.actuation.SyringePump keeps it. */
typedef struct {
    float target_kpa;
    float rate_limit_kpa_s; /* pump speed limit, scaled to the last target step */
    float speed_kpa_s;      /* the motor's speed after its lag */
    float integral_kpa_s;
    float last_error_kpa;
    bool has_last_error;
} pump_loop_t;

static const uint8_t SENSOR_CHANNEL[N_CHAMBERS] = {RIG_SENSOR1_ADC, RIG_SENSOR2_ADC};
static const uint8_t VALVE_BIT[N_CHAMBERS] = {VALVE1, VALVE2};

static pump_loop_t loops[N_CHAMBERS];
static float sensed_kpa[N_CHAMBERS];
static volatile int32_t targets_e3[N_CHAMBERS];
static volatile int32_t readings_e3[N_CHAMBERS];
static volatile uint8_t faults;
static volatile bool vented;

void pressure_open_valves(void)
{
    VALVE_PORT &= (uint8_t)~VALVES;
}

void pressure_init(void)
{
    pressure_open_valves();
    DDRB |= VALVES;
    vented = true;
    for (uint8_t i = 0; i < N_CHAMBERS; i++)
        loops[i].rate_limit_kpa_s = PUMP_MIN_RATE_KPA_S;
    DIDR0 = _BV(ADC0D) | _BV(ADC1D);
    /* AVCC reference: ratiometric with the sensors' supply. 125 kHz ADC clock: 104 us a
     * conversion, eight of them take under a tenth of the control period. */
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
}

static uint16_t adc_convert(uint8_t channel)
{
    ADMUX = _BV(REFS0) | channel;
    ADCSRA |= _BV(ADSC);
    while (ADCSRA & _BV(ADSC))
        ;
    return ADC;
}

/* Averages SENSOR_SAMPLES conversions; false when any is outside the sensor's output band
 * (an open wire reads near 0 V through its pull-down, a short near 5 V). */
static bool read_sensor(uint8_t chamber, float *kpa)
{
    uint16_t sum = 0;
    bool good = true;
    for (uint8_t i = 0; i < SENSOR_SAMPLES; i++) {
        uint16_t counts = adc_convert(SENSOR_CHANNEL[chamber]);
        good &= counts >= SENSOR_FAULT_LOW_COUNTS && counts <= SENSOR_FAULT_HIGH_COUNTS;
        sum += counts;
    }
    /* +0.5: the middle of the ADC's code bin */
    *kpa = ((float)sum / SENSOR_SAMPLES + 0.5f - ZERO_COUNTS) / COUNTS_PER_KPA;
    return good;
}

uint8_t pressure_sample(void)
{
    uint8_t mask = 0;
    for (uint8_t i = 0; i < N_CHAMBERS; i++) {
        float kpa;
        if (!read_sensor(i, &kpa)) {
            mask |= (uint8_t)(1 << i); /* the last good reading stays */
            continue;
        }
        sensed_kpa[i] = kpa;
        int32_t e3 = lroundf(kpa * 1000.0f);
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { readings_e3[i] = e3; }
    }
    faults = mask;
    return mask;
}

/* One period of SyringePump.advance(): PID with conditional integration (no wind-up)
 * inside the step-scaled speed limit, then the motor's first-order lag. */
static float pump_speed(pump_loop_t *loop, float sensed)
{
    const float motor_alpha = 1.0f - expf(-DT_S / PUMP_MOTOR_TIME_CONSTANT_S); /* folded */
    float error = loop->target_kpa - sensed;
    float derivative = loop->has_last_error ? (error - loop->last_error_kpa) / DT_S : 0.0f;
    loop->last_error_kpa = error;
    loop->has_last_error = true;
    float command = PUMP_KP_PER_S * error + PUMP_KI_PER_S2 * loop->integral_kpa_s +
                    PUMP_KD * derivative;
    float limit = loop->rate_limit_kpa_s;
    if (-limit < command && command < limit)
        loop->integral_kpa_s += error * DT_S;
    else
        command = command > 0.0f ? limit : -limit;
    loop->speed_kpa_s += (command - loop->speed_kpa_s) * motor_alpha;
    return loop->speed_kpa_s;
}

void pressure_regulate(void)
{
    for (uint8_t i = 0; i < N_CHAMBERS; i++) {
        int32_t rate = 0;
        if (!vented) {
            rate = lroundf(pump_speed(&loops[i], sensed_kpa[i]) * RIG_PUMP_STEPS_PER_KPA);
            if (rate > PUMP_MAX_STEP_HZ)
                rate = PUMP_MAX_STEP_HZ;
            if (rate < -PUMP_MAX_STEP_HZ)
                rate = -PUMP_MAX_STEP_HZ;
        }
        steppers_set_pump(i, (int16_t)rate);
    }
}

void pressure_set_targets(const int32_t targets_kpa_e3[N_CHAMBERS])
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        for (uint8_t i = 0; i < N_CHAMBERS; i++) {
            pump_loop_t *loop = &loops[i];
            float target = (float)targets_kpa_e3[i] / 1000.0f;
            float step = fabsf(target - loop->target_kpa);
            if (step > 0.0f)
                loop->rate_limit_kpa_s =
                    fminf(fmaxf(step / PUMP_RAMP_TIME_S, PUMP_MIN_RATE_KPA_S), PUMP_MAX_RATE_KPA_S);
            if (vented) {
                loop->integral_kpa_s = 0.0f;
                loop->has_last_error = false;
            }
            loop->target_kpa = target;
            targets_e3[i] = targets_kpa_e3[i];
            VALVE_PORT |= VALVE_BIT[i];
        }
        vented = false;
    }
}

void pressure_vent(void)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        pressure_open_valves();
        vented = true;
        for (uint8_t i = 0; i < N_CHAMBERS; i++) {
            pump_loop_t *loop = &loops[i];
            loop->target_kpa = 0.0f;
            loop->speed_kpa_s = 0.0f;
            loop->integral_kpa_s = 0.0f;
            loop->has_last_error = false;
            targets_e3[i] = 0;
            steppers_set_pump(i, 0);
        }
    }
}

bool pressure_energised(void)
{
    bool any = false;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        for (uint8_t i = 0; i < N_CHAMBERS; i++)
            any |= targets_e3[i] > 0;
    }
    return any;
}

bool pressure_vented(void)
{
    return vented;
}

uint8_t pressure_faults(void)
{
    return faults;
}

void pressure_snapshot(int32_t targets_kpa_e3[N_CHAMBERS], int32_t readings_kpa_e3[N_CHAMBERS])
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        for (uint8_t i = 0; i < N_CHAMBERS; i++) {
            targets_kpa_e3[i] = targets_e3[i];
            readings_kpa_e3[i] = readings_e3[i];
        }
    }
}
