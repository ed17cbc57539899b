/* Step pulses for the two syringe pumps and the stage, from one 10 kHz timer interrupt.
 * Each axis adds its rate (steps/s) to a phase every tick and steps when the phase passes
 * STEP_TICK_HZ, so any integer rate up to half the tick comes out exact on average; a pulse
 * stays high for one tick (100 us, far above the drivers' 1 us minimum).
 *
 * The same interrupt guards the control loop: when no control step has run for
 * CONTROL_STALL_TICKS it opens the vent valves and stops every motor on its own. */
#ifndef STEPPERS_H
#define STEPPERS_H

#include <stdbool.h>
#include <stdint.h>

void steppers_init(void);
/* Signed rate for a pump, steps/s (+ pressurises); |rate| <= STEP_TICK_HZ / 2. */
void steppers_set_pump(uint8_t pump, int16_t steps_per_s);
/* Called by every control step. */
void steppers_control_alive(void);
bool steppers_control_stalled(void);

#endif
