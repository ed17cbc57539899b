/* The two chambers: MPX5100DP sensors on the ADC, a PID per chamber that drives its
 * syringe pump's stepper, and the vent valves. The PID is the Python plant's SyringePump
 * loop (hardware/plant/actuation.py) ported as is, so both firmwares regulate alike. */
#ifndef PRESSURE_H
#define PRESSURE_H

#include <stdbool.h>
#include <stdint.h>

#include "config.h"

void pressure_init(void); /* valves open (vented), targets 0 */

/* Control loop, in this order each period: read the sensors (returns the fault mask, bit i
 * for chamber i+1), then regulate. */
uint8_t pressure_sample(void);
void pressure_regulate(void);

/* New targets (already checked against the limits); closes the vent valves. */
void pressure_set_targets(const int32_t targets_kpa_e3[N_CHAMBERS]);
/* Opens both valves, zeroes the targets and stops the pumps. */
void pressure_vent(void);
/* Only the valves, from the step interrupt when the control loop has stalled. */
void pressure_open_valves(void);

bool pressure_energised(void); /* a target above 0 kPa */
bool pressure_vented(void);
uint8_t pressure_faults(void);
/* The targets and the latest good sensor readings. */
void pressure_snapshot(int32_t targets_kpa_e3[N_CHAMBERS], int32_t readings_kpa_e3[N_CHAMBERS]);

#endif
