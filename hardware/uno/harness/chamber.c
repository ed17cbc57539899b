/* Chamber physics and the pressure sensor: see chamber.h. */
#include "chamber.h"

#include <math.h>

#include "../rig.h"

void chamber_pump_step(chamber_t *c, int direction)
{
    c->pump_steps += direction;
    c->pressure_kpa += direction / (double)RIG_PUMP_STEPS_PER_KPA;
    if (c->pressure_kpa < 0.0)
        c->pressure_kpa = 0.0;
}

void chamber_advance(chamber_t *c, const chamber_params_t *p, double dt_s, bool valve_open)
{
    /* exact over the slice: dp/dt = -leak p, and with the valve open -p / tau as well */
    double rate = p->leak_per_s + (valve_open ? 1.0 / p->vent_time_constant_s : 0.0);
    c->pressure_kpa *= exp(-rate * dt_s);
}

uint32_t chamber_sensor_mv(const chamber_t *c, double noise_kpa)
{
    if (c->sensor_failed)
        return 0;
    double fraction = RIG_SENSOR_ZERO_FRACTION +
                      RIG_SENSOR_FRACTION_PER_KPA * (c->pressure_kpa + noise_kpa);
    double mv = RIG_SUPPLY_MV * fraction;
    /* simavr converts mV * 1023 / AVCC; the real ADC mV * 1024 / AVCC: scale so the
     * firmware sees the datasheet's code */
    mv *= 1024.0 / 1023.0;
    if (mv < 0.0)
        mv = 0.0;
    if (mv > RIG_SUPPLY_MV)
        mv = RIG_SUPPLY_MV;
    return (uint32_t)lround(mv);
}
