/* The Uno's surroundings in the harness: step pulses on the pump and stage pins drive the
 * chamber and stage models, the vent valves and the drivers' enable pin are read from the
 * port registers, the ADC samples the sensors when a conversion starts, and the control
 * loop's timing pin (D12) is timed for the jitter figures. */
#ifndef BOARD_H
#define BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include <sim_avr.h>

#include "../rig.h"
#include "chamber.h"
#include "stage_model.h"

typedef struct {
    uint64_t count;          /* control steps timed */
    double period_min_us, period_max_us, period_sum_us, period_sum_sq_us;
    uint64_t periods;
    double busy_max_us;      /* longest control step (pin high) */
    uint64_t last_rise_cycle;
} loop_timing_t;

typedef struct {
    avr_t *avr;
    const uint64_t *cycle_base; /* cycles before the last reset, so time never goes back */
    chamber_params_t chamber_params;
    chamber_t chambers[RIG_N_CHAMBERS];
    stage_model_t stage;
    uint64_t rng_state;
    loop_timing_t timing;
    bool switch_level;
    int switch_stuck; /* -1: follows the carriage; 0 / 1: stuck open / pressed (injected) */
} board_t;

void board_init(board_t *b, avr_t *avr, const uint64_t *cycle_base, uint64_t seed);
/* Leak and venting over dt_s of simulated time. */
void board_advance(board_t *b, double dt_s);
/* After a reset: the switch's level is driven again into the cleared PIN register. */
void board_after_reset(board_t *b);
bool board_valve_open(const board_t *b, int chamber);
bool board_drivers_enabled(const board_t *b);
/* Injects a stuck home switch (-1 ends it); the firmware sees the level at once. */
void board_stick_switch(board_t *b, int stuck);
uint64_t board_cycles(const board_t *b);

#endif
