/* Stage mechanics: see stage_model.h. */
#include "stage_model.h"

#include <math.h>

#include "../rig.h"

void stage_model_init(stage_model_t *s, double start_mm, double backlash_mm)
{
    s->backlash_mm = backlash_mm;
    s->motor_steps = lround(start_mm * RIG_STAGE_STEPS_PER_MM);
    s->carriage_mm = stage_model_motor_mm(s);
}

double stage_model_motor_mm(const stage_model_t *s)
{
    return (double)s->motor_steps / RIG_STAGE_STEPS_PER_MM;
}

void stage_model_step(stage_model_t *s, int direction)
{
    s->motor_steps += direction;
    double motor = stage_model_motor_mm(s);
    /* the carriage stays in [motor - backlash, motor] */
    if (s->carriage_mm < motor - s->backlash_mm)
        s->carriage_mm = motor - s->backlash_mm;
    if (s->carriage_mm > motor)
        s->carriage_mm = motor;
}

bool stage_model_switch_pressed(const stage_model_t *s)
{
    return s->carriage_mm <= 1e-9;
}
