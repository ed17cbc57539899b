/* The stage stepper: absolute moves in the step-counter frame, homing against the switch,
 * and the step-level motion that the step interrupt drives. Like the emulator
 * (hardware/stage.py) it moves at constant speed and does not compensate backlash: the
 * step counter is what SREAD reports, and after a +x move the carriage sits up to the
 * backlash short of it. */
#ifndef STAGE_H
#define STAGE_H

#include <stdbool.h>
#include <stdint.h>

void stage_init(void);
/* Start a move to a microstep; 0, ERR_BUSY while homing, or ERR_NOT_HOMED. */
uint8_t stage_move(int32_t target_steps);
/* Start homing: off the switch if it is pressed, 1 mm further, then back onto it in -x;
 * the counter is zeroed where the switch trips. 0 or ERR_BUSY. */
uint8_t stage_home(void);
void stage_stop(void); /* at once; an interrupted homing leaves the stage unhomed */

bool stage_busy(void); /* moving or homing */
void stage_snapshot(int32_t *position_steps, int32_t *target_steps, bool *moving, bool *homed);

/* Step interrupt only: advances the motion by one tick; true when the stage steps now. */
bool stage_tick(void);

#endif
