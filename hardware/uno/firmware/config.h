/*
 * Compile-time configuration of the firmware: identity, the hard safety limits that no host
 * can change, timing, and the pump and stage parameters. The pump figures are the Python
 * plant's defaults (hardware/data/default_plant.json, section "pump"), the stage figures
 * hardware.stage.StageConfig's, so the firmware in simavr and the emulator regulate alike.
 */
#ifndef CONFIG_H
#define CONFIG_H

#include "../rig.h"

#ifndef FIRMWARE_VERSION
#define FIRMWARE_VERSION "0+unknown"
#endif
#define FIRMWARE_ID "catheter-uno-fw-" FIRMWARE_VERSION
#define PROTOCOL_VERSION 2
#define N_CHAMBERS RIG_N_CHAMBERS

/* ---- hard limits, reported by LIMITS ---------------------------------------------------
 * Fixed-point units carry their scale in the name: _kpa_e3 is kPa x 1000 (the wire's three
 * decimals), _mm_e4 is mm x 10^4 (the wire's four decimals). */
#define LIMIT_MIN_PRESSURE_KPA_E3 0L
#define LIMIT_MAX_PRESSURE_KPA_E3 60000L
#define LIMIT_STAGE_MIN_MM_E4 (-50000L)
#define LIMIT_STAGE_MAX_MM_E4 400000L

/* ---- timing --------------------------------------------------------------------------- */
#define CONTROL_HZ 100          /* pressure loop, link watchdog (Timer1) */
#define STEP_TICK_HZ 10000U     /* step generation (Timer2); a pulse lasts one tick */
#define WATCHDOG_MS 2000UL      /* link watchdog: silence allowed while energised */
#define CONTROL_STALL_TICKS 300 /* step ticks (30 ms) without a control step = stalled */

/* ---- syringe pumps (default_plant.json "pump") ----------------------------------------- */
#define PUMP_KP_PER_S 8.0f
#define PUMP_KI_PER_S2 4.0f
#define PUMP_KD 0.0f
#define PUMP_RAMP_TIME_S 1.2f
#define PUMP_MIN_RATE_KPA_S 5.0f
#define PUMP_MAX_RATE_KPA_S 80.0f
#define PUMP_MOTOR_TIME_CONSTANT_S 0.04f
#define PUMP_MAX_STEP_HZ 5000 /* half the step tick: one pulse high, one low */

/* ---- pressure sensors ---------------------------------------------------------------- */
#define SENSOR_SAMPLES 4          /* ADC conversions averaged per control step */
#define SENSOR_FAULT_LOW_COUNTS 10    /* < 49 mV: open wire (pulled down) or dead sensor */
#define SENSOR_FAULT_HIGH_COUNTS 1013 /* > 4.95 V: output shorted to the supply */

/* ---- stage (hardware.stage.StageConfig) ---------------------------------------------- */
#define STAGE_SPEED_STEPS_S 4000U      /* 10 mm/s */
#define STAGE_HOME_SPEED_STEPS_S 2000U /* 5 mm/s */
#define STAGE_HOME_BACKOFF_STEPS 400L  /* 1 mm past the point where the switch opens */
#define STAGE_HOME_RELEASE_MAX_STEPS 4000L /* 10 mm: a switch that never opens is broken */
#define STAGE_HOME_MAX_STEPS 24000L    /* 60 mm: give up seeking the switch after this */

#endif
