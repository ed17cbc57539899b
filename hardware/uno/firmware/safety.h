/* The latch (e-stop, watchdog, sensor), kept in EEPROM, and the link watchdog.
 *
 * A trip vents both chambers, stops the stage, zeroes the targets and latches. The first
 * reason stays until RESET (first-out, so the operator sees what tripped first). The latch
 * record survives a reset, a brown-out and the reset an Uno does when its port opens; see
 * docs/firmware.md, "Latch in EEPROM". */
#ifndef SAFETY_H
#define SAFETY_H

#include <avr/pgmspace.h>
#include <stdbool.h>
#include <stdint.h>

typedef enum {
    LATCH_NONE = 0,
    LATCH_ESTOP = 1,
    LATCH_WATCHDOG = 2,
    LATCH_SENSOR = 3,
} latch_reason_t;

/* Restores the latch from EEPROM; a hardware-watchdog reset (WDRF in reset_flags) latches
 * with reason watchdog. */
void safety_init(uint8_t reset_flags);

void safety_trip(latch_reason_t reason); /* any context */
void safety_clear(void);                 /* RESET */
bool safety_latched(void);
latch_reason_t safety_reason(void);
PGM_P safety_reason_word(latch_reason_t reason); /* "none", "estop", ... */

void safety_note_request(void); /* main loop: a line decoded (any verb) */
void safety_control_step(void); /* control loop: link watchdog, latch LED */
void safety_persist(void);      /* main loop: write a changed latch to EEPROM */

#endif
