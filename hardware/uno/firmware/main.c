/*
 * Firmware of the catheter rig's Arduino Uno (ATmega328P, 16 MHz), protocol version 2.
 *
 * Three contexts: the step interrupt (Timer2, 10 kHz: step pulses, control-loop stall
 * guard), the control interrupt (Timer1, 100 Hz: sensors, PID, link watchdog; nestable)
 * and this main loop, which cuts request lines, answers them and kicks the hardware
 * watchdog only while the control loop is alive. docs/firmware.md describes the whole.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <string.h>

#include "commands.h"
#include "control.h"
#include "frame.h"
#include "line.h"
#include "pressure.h"
#include "safety.h"
#include "stage.h"
#include "steppers.h"
#include "uart.h"

/* MCUSR, saved before anything else runs (and before .bss is cleared). */
static uint8_t reset_flags __attribute__((section(".noinit")));

static void save_reset_flags(void) __attribute__((naked, used, section(".init3")));
static void save_reset_flags(void)
{
    reset_flags = MCUSR;
    MCUSR = 0;
    wdt_disable(); /* a watchdog reset leaves the watchdog running at its shortest period */
}

/* Paint the free RAM between the static data and the stack, so the peak stack use can be
 * read afterwards (the harness reports the untouched gap; a debugger can read it on a
 * real board). Runs once before main(), while the stack is still empty. */
#define STACK_PAINT 0xC5
extern uint8_t _end;
extern uint8_t __stack;
static void paint_stack(void) __attribute__((naked, used, section(".init3")));
static void paint_stack(void)
{
    for (uint8_t *p = &_end; p <= &__stack; p++)
        *p = STACK_PAINT;
}

static line_t line;
static char last_line[MAX_REQUEST_BYTES]; /* the last request that decoded ... */
static uint8_t last_len;
static reply_t last_reply;                /* ... and its reply, for a retried line */
static reply_t framing_reply;

static void send(const reply_t *r)
{
    uart_write(r->text, r->len);
}

static void answer_line(char *text, uint8_t len)
{
    /* a byte-identical repeat (the host retrying after a lost reply) is answered from
     * memory without acting twice */
    if (len == last_len && memcmp(text, last_line, len) == 0) {
        safety_note_request();
        send(&last_reply);
        return;
    }
    request_t rq;
    if (!frame_check(text, len, &rq, &framing_reply)) {
        reply_finish(&framing_reply);
        send(&framing_reply);
        return;
    }
    safety_note_request();
    memcpy(last_line, text, len);
    last_len = len;
    frame_split(text, len, &rq);
    commands_execute(&rq, &last_reply);
    send(&last_reply);
}

static void serve(void)
{
    switch (line_poll(&line)) {
    case LINE_READY:
        answer_line(line.text, line.len);
        break;
    case LINE_OVERLONG:
        reply_begin(&framing_reply, 0);
        reply_error(&framing_reply, ERR_MALFORMED);
        reply_text_P(&framing_reply, PSTR("request longer than 96 bytes dropped"));
        reply_finish(&framing_reply);
        send(&framing_reply);
        break;
    default:
        break;
    }
}

int main(void)
{
    pressure_init(); /* vent valves open before anything else: power-up is vented */
    steppers_init();
    stage_init();
    uart_init();
    safety_init(reset_flags);
    control_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    wdt_enable(WDTO_250MS);
    sei();
    uint32_t kicked_at = 0;
    for (;;) {
        uint32_t ticks = control_ticks();
        if (ticks != kicked_at) { /* both this loop and the control loop are alive */
            wdt_reset();
            kicked_at = ticks;
        }
        safety_persist();
        serve();
        cli();
        if (!uart_rx_pending()) {
            sleep_enable();
            sei(); /* the instruction after sei runs before any interrupt: no lost wake-up */
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
