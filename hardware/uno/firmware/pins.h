/* The rig's pins (rig.h) as ATmega328P registers and bit masks. */
#ifndef PINS_H
#define PINS_H

#include <avr/io.h>

#include "../rig.h"

#define HOME_SWITCH_PRESSED() ((PIND & _BV(RIG_HOME_SWITCH_BIT)) != 0)

#define STEP_PORT PORTD
#define PUMP1_STEP _BV(RIG_PUMP1_STEP_BIT)
#define PUMP2_STEP _BV(RIG_PUMP2_STEP_BIT)
#define STAGE_STEP _BV(RIG_STAGE_STEP_BIT)
#define STEP_MASK (PUMP1_STEP | PUMP2_STEP | STAGE_STEP)

#define PUMP_DIR_PORT PORTD
#define PUMP1_DIR _BV(RIG_PUMP1_DIR_BIT)
#define PUMP2_DIR _BV(RIG_PUMP2_DIR_BIT)

#define STAGE_DIR_PORT PORTB
#define STAGE_DIR _BV(RIG_STAGE_DIR_BIT)
#define DRIVERS_EN _BV(RIG_DRIVERS_EN_BIT)
#define VALVE_PORT PORTB
#define VALVE1 _BV(RIG_VALVE1_BIT)
#define VALVE2 _BV(RIG_VALVE2_BIT)
#define VALVES (VALVE1 | VALVE2)
#define LOOP_PIN _BV(RIG_LOOP_PIN_BIT)
#define LED _BV(RIG_LED_BIT)

#endif
