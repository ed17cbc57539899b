/* Step generation and the control-loop stall guard: see steppers.h. */
#include "steppers.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"
#include "pins.h"
#include "pressure.h"
#include "stage.h"

typedef struct {
    uint16_t rate; /* steps/s */
    uint16_t phase;
} pump_axis_t;

static volatile pump_axis_t pumps[N_CHAMBERS];
static volatile uint16_t ticks_since_control;
static volatile bool stalled;

static const uint8_t PUMP_STEP[N_CHAMBERS] = {PUMP1_STEP, PUMP2_STEP};
static const uint8_t PUMP_DIR[N_CHAMBERS] = {PUMP1_DIR, PUMP2_DIR};

void steppers_init(void)
{
    STEP_PORT &= (uint8_t)~STEP_MASK;
    DDRD |= STEP_MASK | PUMP1_DIR | PUMP2_DIR;
    DDRB |= STAGE_DIR | DRIVERS_EN;
    PORTB &= (uint8_t)~DRIVERS_EN; /* enabled; a reset floats the pin, the pull-up disables */
    /* Timer2, CTC, clk/8 = 2 MHz, 200 counts: 10 kHz */
    TCCR2A = _BV(WGM21);
    TCCR2B = _BV(CS21);
    OCR2A = (uint8_t)(RIG_F_CPU_HZ / 8UL / STEP_TICK_HZ - 1UL);
    TIMSK2 = _BV(OCIE2A);
}

void steppers_set_pump(uint8_t pump, int16_t steps_per_s)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (stalled)
            steps_per_s = 0;
        if (steps_per_s >= 0)
            PUMP_DIR_PORT |= PUMP_DIR[pump];
        else
            PUMP_DIR_PORT &= (uint8_t)~PUMP_DIR[pump];
        pumps[pump].rate = (uint16_t)(steps_per_s >= 0 ? steps_per_s : -steps_per_s);
    }
}

void steppers_control_alive(void)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { ticks_since_control = 0; }
}

bool steppers_control_stalled(void)
{
    return stalled;
}

static void stop_everything(void)
{
    stalled = true;
    pressure_open_valves();
    for (uint8_t i = 0; i < N_CHAMBERS; i++)
        pumps[i].rate = 0;
    stage_stop();
}

ISR(TIMER2_COMPA_vect)
{
    STEP_PORT &= (uint8_t)~STEP_MASK; /* end the pulses of the previous tick */
    uint8_t pulses = 0;
    for (uint8_t i = 0; i < N_CHAMBERS; i++) {
        uint16_t phase = pumps[i].phase + pumps[i].rate;
        if (phase >= STEP_TICK_HZ) {
            phase -= STEP_TICK_HZ;
            pulses |= PUMP_STEP[i];
        }
        pumps[i].phase = phase;
    }
    if (stage_tick())
        pulses |= STAGE_STEP;
    STEP_PORT |= pulses;
    if (ticks_since_control < CONTROL_STALL_TICKS && ++ticks_since_control == CONTROL_STALL_TICKS)
        stop_everything();
}
