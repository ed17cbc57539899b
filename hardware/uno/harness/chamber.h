/* One chamber of the simulated board: the syringe pump's step pulses, the leak and the
 * vent valve act on its pressure, and its MPX5100DP sensor turns that into a voltage.
 * The physics is the pump/leak/vent part of the Python plant
 * (hardware/plant/actuation.py, SyringePump.advance and vent): the harness gets the same
 * figures from hardware.plant.config on its command line. */
#ifndef CHAMBER_H
#define CHAMBER_H

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    double leak_per_s;           /* pump.leak_per_s */
    double vent_time_constant_s; /* pump.vent_time_constant_s */
    double noise_sigma_kpa;      /* sensor.noise_sigma_kpa */
} chamber_params_t;

typedef struct {
    double pressure_kpa; /* gauge; never below 0, as the Python plant clamps it */
    long pump_steps;     /* net plunger travel, microsteps */
    bool sensor_failed;  /* injected: the sensor's output reads 0 V (open wire) */
} chamber_t;

/* One microstep of the pump: +1 pressurises, -1 draws back. */
void chamber_pump_step(chamber_t *c, int direction);
/* Leak and, with the valve open, venting over dt_s. */
void chamber_advance(chamber_t *c, const chamber_params_t *p, double dt_s, bool valve_open);
/* The sensor's output in mV for a reading with the given noise (kPa). */
uint32_t chamber_sensor_mv(const chamber_t *c, double noise_kpa);

#endif
