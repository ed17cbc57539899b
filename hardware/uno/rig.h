/*
 * The rig's wiring and mechanics: what the firmware and the simulated board (the harness)
 * must agree on, kept in one header so a pin or a step size cannot differ between them.
 * Plain numbers only (no avr-libc), so the harness compiles it on the host.
 * docs/firmware.md has the wiring diagram behind these pins.
 */
#ifndef RIG_H
#define RIG_H

#define RIG_F_CPU_HZ 16000000UL
#define RIG_UART_BAUD 115200UL
#define RIG_N_CHAMBERS 2

/* ---- pins (Arduino Uno header name in the comment) ---------------------------------- */
/* Port D */
#define RIG_HOME_SWITCH_BIT 2 /* D2: normally-closed switch to GND, pull-up: HIGH = pressed */
#define RIG_PUMP1_STEP_BIT 3  /* D3: chamber 1 syringe pump driver STEP */
#define RIG_PUMP1_DIR_BIT 4   /* D4: chamber 1 pump DIR, HIGH = pressurise */
#define RIG_PUMP2_STEP_BIT 5  /* D5: chamber 2 pump STEP */
#define RIG_PUMP2_DIR_BIT 6   /* D6: chamber 2 pump DIR, HIGH = pressurise */
#define RIG_STAGE_STEP_BIT 7  /* D7: stage driver STEP */
/* Port B */
#define RIG_STAGE_DIR_BIT 0    /* D8: stage DIR, HIGH = +x */
#define RIG_DRIVERS_EN_BIT 1   /* D9: all three drivers' /ENABLE, LOW = enabled (pull-up) */
#define RIG_VALVE1_BIT 2       /* D10: chamber 1 vent valve, HIGH = energised = closed */
#define RIG_VALVE2_BIT 3       /* D11: chamber 2 vent valve, HIGH = energised = closed */
#define RIG_LOOP_PIN_BIT 4     /* D12: high while a control step runs (scope / harness) */
#define RIG_LED_BIT 5          /* D13: on-board LED, on while latched */
/* Port C (analog) */
#define RIG_SENSOR1_ADC 0 /* A0: chamber 1 pressure sensor output */
#define RIG_SENSOR2_ADC 1 /* A1: chamber 2 pressure sensor output */

/* ---- mechanics ------------------------------------------------------------------------ */
/* Syringe pump: one microstep of the plunger changes the chamber pressure by 1/50 kPa
 * (calibrate per syringe and chamber; the harness's chamber model uses the same figure). */
#define RIG_PUMP_STEPS_PER_KPA 50
/* Stage: 200-step motor, 16 microsteps, 8 mm lead screw (hardware.stage.StageConfig). */
#define RIG_STAGE_STEPS_PER_MM 400

/* ---- pressure sensor: NXP MPX5100DP, port P2 open to air (gauge) --------------------- */
/* Vout = Vs * (0.009 * P_kPa + 0.04), ratiometric to the 5 V supply that is also AVCC. */
#define RIG_SUPPLY_MV 5000
#define RIG_SENSOR_ZERO_FRACTION 0.04
#define RIG_SENSOR_FRACTION_PER_KPA 0.009

#endif
