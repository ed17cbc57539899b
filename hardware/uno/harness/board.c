/* Pins, ADC and timing of the simulated board: see board.h. */
#include "board.h"

#include <math.h>

#include <avr_adc.h>
#include <avr_extint.h>
#include <avr_ioport.h>
#include <sim_irq.h>

/* ATmega328P data-space addresses of the port registers */
#define DDRB_ADDR 0x24
#define PORTB_ADDR 0x25
#define PORTD_ADDR 0x2B

static bool port_bit(const board_t *b, unsigned addr, unsigned bit)
{
    return (b->avr->data[addr] >> bit) & 1;
}

/* An output pin driven high: DDR set and PORT set (a floating pin reads as its pull). */
static bool driven_high(const board_t *b, unsigned bit)
{
    return port_bit(b, DDRB_ADDR, bit) && port_bit(b, PORTB_ADDR, bit);
}

uint64_t board_cycles(const board_t *b)
{
    return *b->cycle_base + b->avr->cycle;
}

bool board_valve_open(const board_t *b, int chamber)
{
    /* normally-open valves: closed only while energised */
    return !driven_high(b, chamber == 0 ? RIG_VALVE1_BIT : RIG_VALVE2_BIT);
}

bool board_drivers_enabled(const board_t *b)
{
    /* /ENABLE has a pull-up: enabled only while driven low */
    return port_bit(b, DDRB_ADDR, RIG_DRIVERS_EN_BIT) &&
           !port_bit(b, PORTB_ADDR, RIG_DRIVERS_EN_BIT);
}

static double gaussian(board_t *b)
{
    /* xorshift64* and Box-Muller: seeded, so a run repeats exactly */
    double u[2];
    for (int i = 0; i < 2; i++) {
        uint64_t x = b->rng_state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        b->rng_state = x;
        u[i] = ((x * 2685821657736338717ULL) >> 11) * (1.0 / 9007199254740992.0);
    }
    return sqrt(-2.0 * log(u[0] + 1e-300)) * cos(2.0 * M_PI * u[1]);
}

static void drive_switch(board_t *b)
{
    bool pressed = b->switch_stuck >= 0 ? b->switch_stuck : stage_model_switch_pressed(&b->stage);
    if (pressed == b->switch_level)
        return;
    b->switch_level = pressed;
    avr_raise_irq(avr_io_getirq(b->avr, AVR_IOCTL_IOPORT_GETIRQ('D'), RIG_HOME_SWITCH_BIT),
                  pressed); /* NC switch, pull-up: pressed = open = HIGH */
}

static void on_pump_step(struct avr_irq_t *irq, uint32_t value, void *param)
{
    board_t *b = param;
    if (!value || !board_drivers_enabled(b))
        return;
    int chamber = irq->irq == RIG_PUMP1_STEP_BIT ? 0 : 1;
    unsigned dir_bit = chamber == 0 ? RIG_PUMP1_DIR_BIT : RIG_PUMP2_DIR_BIT;
    chamber_pump_step(&b->chambers[chamber], port_bit(b, PORTD_ADDR, dir_bit) ? 1 : -1);
}

static void on_stage_step(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    board_t *b = param;
    if (!value || !board_drivers_enabled(b))
        return;
    stage_model_step(&b->stage, port_bit(b, PORTB_ADDR, RIG_STAGE_DIR_BIT) ? 1 : -1);
    drive_switch(b);
}

static void on_loop_pin(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    board_t *b = param;
    loop_timing_t *t = &b->timing;
    uint64_t now = board_cycles(b);
    double us_per_cycle = 1e6 / b->avr->frequency;
    if (value) {
        if (t->count && now > t->last_rise_cycle) {
            double period = (now - t->last_rise_cycle) * us_per_cycle;
            if (!t->periods || period < t->period_min_us)
                t->period_min_us = period;
            if (!t->periods || period > t->period_max_us)
                t->period_max_us = period;
            t->period_sum_us += period;
            t->period_sum_sq_us += period * period;
            t->periods++;
        }
        t->count++;
        t->last_rise_cycle = now;
    } else if (t->count) {
        double busy = (now - t->last_rise_cycle) * us_per_cycle;
        if (busy > t->busy_max_us)
            t->busy_max_us = busy;
    }
}

static void on_adc_start(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    board_t *b = param;
    union {
        avr_adc_mux_t mux;
        uint32_t v;
    } e = {.v = value};
    int channel = (int)e.mux.src;
    int chamber = channel == RIG_SENSOR1_ADC ? 0 : channel == RIG_SENSOR2_ADC ? 1 : -1;
    if (e.mux.kind != ADC_MUX_SINGLE || chamber < 0)
        return;
    double noise = b->chamber_params.noise_sigma_kpa * gaussian(b);
    avr_raise_irq(avr_io_getirq(b->avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channel),
                  chamber_sensor_mv(&b->chambers[chamber], noise));
}

/* INT0/INT1 sit on D2 (the switch) and D3 (pump 1 STEP). The firmware uses neither, but
 * simavr polls a level-triggered pin every cycle while it is low (its reset default),
 * which costs most of the simulation's time; edge-like behaviour changes nothing here. */
static void no_level_polling(board_t *b)
{
    avr_extint_set_strict_lvl_trig(b->avr, 0, 0);
    avr_extint_set_strict_lvl_trig(b->avr, 1, 0);
}

void board_init(board_t *b, avr_t *avr, const uint64_t *cycle_base, uint64_t seed)
{
    b->avr = avr;
    b->cycle_base = cycle_base;
    b->rng_state = seed * 0x9E3779B97F4A7C15ULL + 0x2545F4914F6CDD1DULL;
    avr_irq_t *port_d = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 0);
    avr_irq_t *port_b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 0);
    avr_irq_register_notify(port_d + RIG_PUMP1_STEP_BIT, on_pump_step, b);
    avr_irq_register_notify(port_d + RIG_PUMP2_STEP_BIT, on_pump_step, b);
    avr_irq_register_notify(port_d + RIG_STAGE_STEP_BIT, on_stage_step, b);
    avr_irq_register_notify(port_b + RIG_LOOP_PIN_BIT, on_loop_pin, b);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
                            on_adc_start, b);
    b->switch_stuck = -1;
    b->switch_level = !stage_model_switch_pressed(&b->stage);
    no_level_polling(b);
    drive_switch(b);
}

void board_stick_switch(board_t *b, int stuck)
{
    b->switch_stuck = stuck;
    drive_switch(b);
}

void board_after_reset(board_t *b)
{
    no_level_polling(b);
    /* the pin's irq filters repeats: toggle it so the new level reaches PIND */
    b->switch_level = !b->switch_level;
    avr_raise_irq(avr_io_getirq(b->avr, AVR_IOCTL_IOPORT_GETIRQ('D'), RIG_HOME_SWITCH_BIT),
                  b->switch_level);
    drive_switch(b);
}

void board_advance(board_t *b, double dt_s)
{
    for (int i = 0; i < RIG_N_CHAMBERS; i++)
        chamber_advance(&b->chambers[i], &b->chamber_params, dt_s, board_valve_open(b, i));
}
