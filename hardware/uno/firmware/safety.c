/* Latch, EEPROM record and link watchdog: see safety.h. */
#include "safety.h"

#include <avr/eeprom.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"
#include "control.h"
#include "pins.h"
#include "pressure.h"
#include "stage.h"

/* EEPROM bytes 0..2: magic, reason, ~reason. A virgin EEPROM (all 0xFF) means "never
 * latched"; any other record that does not check comes up latched (estop). */
#define RECORD_MAGIC_ADDR ((uint8_t *)0)
#define RECORD_REASON_ADDR ((uint8_t *)1)
#define RECORD_CHECK_ADDR ((uint8_t *)2)
#define RECORD_MAGIC 0xA5
#define ERASED 0xFF

#define WATCHDOG_TICKS ((uint32_t)WATCHDOG_MS * CONTROL_HZ / 1000UL)

static volatile latch_reason_t reason;
static volatile bool persist_pending;
static volatile uint32_t last_request_tick;

static latch_reason_t read_record(void)
{
    uint8_t magic = eeprom_read_byte(RECORD_MAGIC_ADDR);
    uint8_t stored = eeprom_read_byte(RECORD_REASON_ADDR);
    uint8_t check = eeprom_read_byte(RECORD_CHECK_ADDR);
    if (magic == ERASED && stored == ERASED && check == ERASED) {
        persist_pending = true; /* write a "none" record */
        return LATCH_NONE;
    }
    if (magic == RECORD_MAGIC && (uint8_t)(check ^ stored) == 0xFF && stored <= LATCH_SENSOR)
        return (latch_reason_t)stored;
    persist_pending = true;
    return LATCH_ESTOP;
}

void safety_init(uint8_t reset_flags)
{
    DDRB |= LED;
    reason = read_record();
    if ((reset_flags & _BV(WDRF)) && reason == LATCH_NONE) {
        reason = LATCH_WATCHDOG; /* the firmware hung and the hardware watchdog reset it */
        persist_pending = true;
    }
}

void safety_persist(void)
{
    if (!persist_pending)
        return;
    uint8_t stored;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        stored = (uint8_t)reason;
        persist_pending = false;
    }
    /* update: a byte that already holds the value is not rewritten (EEPROM wear) */
    eeprom_update_byte(RECORD_REASON_ADDR, stored);
    eeprom_update_byte(RECORD_CHECK_ADDR, (uint8_t)~stored);
    eeprom_update_byte(RECORD_MAGIC_ADDR, RECORD_MAGIC);
}

void safety_trip(latch_reason_t why)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        pressure_vent();
        stage_stop();
        if (reason == LATCH_NONE) {
            reason = why;
            persist_pending = true;
        }
    }
}

void safety_clear(void)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (reason != LATCH_NONE)
            persist_pending = true;
        reason = LATCH_NONE;
    }
    safety_persist();
}

bool safety_latched(void)
{
    return reason != LATCH_NONE;
}

latch_reason_t safety_reason(void)
{
    return reason;
}

PGM_P safety_reason_word(latch_reason_t why)
{
    switch (why) {
    case LATCH_ESTOP:
        return PSTR("estop");
    case LATCH_WATCHDOG:
        return PSTR("watchdog");
    case LATCH_SENSOR:
        return PSTR("sensor");
    default:
        return PSTR("none");
    }
}

void safety_note_request(void)
{
    uint32_t now = control_ticks();
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { last_request_tick = now; }
}

void safety_control_step(void)
{
    /* armed while energised: a target above 0 kPa, or the stage moving or homing */
    if ((pressure_energised() || stage_busy()) &&
        control_ticks() - last_request_tick >= WATCHDOG_TICKS)
        safety_trip(LATCH_WATCHDOG);
    if (reason != LATCH_NONE)
        PORTB |= LED;
    else
        PORTB &= (uint8_t)~LED;
}
