/* The stage of the simulated board: lead-screw nut driven by the step pulses, carriage
 * with backlash (a play operator, as hardware/stage.py models it), and the home switch,
 * pressed while the carriage is at or below world 0 mm. */
#ifndef STAGE_MODEL_H
#define STAGE_MODEL_H

#include <stdbool.h>

typedef struct {
    double backlash_mm;
    long motor_steps;   /* world frame, 0 at the switch */
    double carriage_mm; /* world frame */
} stage_model_t;

void stage_model_init(stage_model_t *s, double start_mm, double backlash_mm);
void stage_model_step(stage_model_t *s, int direction);
double stage_model_motor_mm(const stage_model_t *s);
bool stage_model_switch_pressed(const stage_model_t *s);

#endif
