/* Command handlers: see commands.h. The checks run in the emulator's order (argument
 * count and numbers, then the latch, then the limits, then the stage's state), so both
 * firmwares answer a request that breaks several rules with the same code. */
#include "commands.h"

#include <string.h>

#include "config.h"
#include "decimal.h"
#include "pressure.h"
#include "safety.h"
#include "stage.h"
#include "steppers.h"
#include "control.h"

#define KPA_DECIMALS 3
#define MM_DECIMALS 4
#define S_DECIMALS 3
#define MM_E4_PER_STEP (10000L / RIG_STAGE_STEPS_PER_MM)
#define MICROMM_PER_STEP (1000000L / RIG_STAGE_STEPS_PER_MM)

_Static_assert(10000L % RIG_STAGE_STEPS_PER_MM == 0, "a microstep must be a whole 1e-4 mm");

typedef void (*handler_t)(const request_t *rq, reply_t *r);

static void refuse(reply_t *r, uint8_t code, PGM_P message)
{
    reply_error(r, code);
    reply_text_P(r, message);
}

static void quoted(reply_t *r, const char *text, uint8_t len)
{
    reply_text_P(r, PSTR("'"));
    reply_text_n(r, text, len);
    reply_text_P(r, PSTR("'"));
}

/* BAD_ARGUMENT unless the request has `count` arguments: "<what> needs ..." */
static bool expect_count(const request_t *rq, reply_t *r, uint8_t count, PGM_P what)
{
    if (rq->argc == count)
        return true;
    reply_error(r, ERR_BAD_ARGUMENT);
    reply_text_P(r, what);
    reply_text_P(r, PSTR(" needs "));
    reply_text_uint(r, count);
    reply_text_P(r, PSTR(" fields, got "));
    reply_text_uint(r, rq->argc);
    reply_text_P(r, PSTR(": "));
    quoted(r, rq->args_text, rq->args_len);
    return false;
}

static bool parse_number(const char *word, decimal_t *value, reply_t *r, PGM_P what)
{
    if (decimal_parse(word, value))
        return true;
    reply_error(r, ERR_BAD_ARGUMENT);
    reply_text_P(r, PSTR("field "));
    reply_text_P(r, what);
    reply_text_P(r, PSTR(" is not a decimal number: "));
    quoted(r, word, (uint8_t)strlen(word));
    return false;
}

static bool refuse_if_latched(reply_t *r, PGM_P verb)
{
    if (!safety_latched())
        return false;
    reply_error(r, ERR_ESTOP_LATCHED);
    reply_text_P(r, PSTR("e-stop latched: "));
    reply_text_P(r, verb);
    reply_text_P(r, PSTR(" refused until RESET"));
    return true;
}

static bool refuse_if_sensor_fault(reply_t *r)
{
    uint8_t faults = pressure_faults();
    if (!faults)
        return false;
    uint8_t chamber = 1;
    while (!(faults & 1)) {
        faults >>= 1;
        chamber++;
    }
    reply_error(r, ERR_SENSOR_FAULT);
    reply_text_P(r, PSTR("pressure sensor of chamber "));
    reply_text_uint(r, chamber);
    reply_text_P(r, PSTR(" not answering"));
    return true;
}

static void do_version(const request_t *rq, reply_t *r)
{
    if (!expect_count(rq, r, 0, PSTR("VERSION")))
        return;
    reply_ok(r);
    reply_word_P(r, PSTR(FIRMWARE_ID));
    reply_uint(r, PROTOCOL_VERSION);
    reply_uint(r, N_CHAMBERS);
    reply_uint(r, WATCHDOG_MS);
}

static void do_limits(const request_t *rq, reply_t *r)
{
    if (!expect_count(rq, r, 0, PSTR("LIMITS")))
        return;
    reply_ok(r);
    reply_fixed(r, LIMIT_MIN_PRESSURE_KPA_E3, KPA_DECIMALS);
    reply_fixed(r, LIMIT_MAX_PRESSURE_KPA_E3, KPA_DECIMALS);
    reply_fixed(r, LIMIT_STAGE_MIN_MM_E4, MM_DECIMALS);
    reply_fixed(r, LIMIT_STAGE_MAX_MM_E4, MM_DECIMALS);
}

static void do_status(const request_t *rq, reply_t *r)
{
    if (!expect_count(rq, r, 0, PSTR("STATUS")))
        return;
    int32_t targets[N_CHAMBERS], readings[N_CHAMBERS], position, target;
    bool moving, homed;
    pressure_snapshot(targets, readings);
    stage_snapshot(&position, &target, &moving, &homed);
    reply_ok(r);
    reply_uint(r, safety_latched());
    reply_uint(r, homed);
    reply_uint(r, moving);
    reply_fixed(r, (int32_t)control_clock_ms(), S_DECIMALS);
    reply_fixed(r, position * MM_E4_PER_STEP, MM_DECIMALS);
    reply_uint(r, N_CHAMBERS);
    for (uint8_t i = 0; i < N_CHAMBERS; i++)
        reply_fixed(r, targets[i], KPA_DECIMALS);
    for (uint8_t i = 0; i < N_CHAMBERS; i++)
        reply_fixed(r, readings[i], KPA_DECIMALS);
    reply_uint(r, pressure_vented());
    reply_word_P(r, safety_reason_word(safety_reason()));
    reply_uint(r, pressure_faults());
}

static void pressure_limit_refusal(const request_t *rq, reply_t *r, uint8_t chamber)
{
    reply_error(r, ERR_LIMIT_EXCEEDED);
    reply_text_P(r, PSTR("pressure targets ["));
    for (uint8_t i = 0; i < N_CHAMBERS; i++) {
        if (i)
            reply_text_P(r, PSTR(", "));
        reply_text(r, rq->argv[i]);
    }
    reply_text_P(r, PSTR("] kPa outside the safety limits ["));
    reply_text_fixed(r, LIMIT_MIN_PRESSURE_KPA_E3, KPA_DECIMALS);
    reply_text_P(r, PSTR(", "));
    reply_text_fixed(r, LIMIT_MAX_PRESSURE_KPA_E3, KPA_DECIMALS);
    reply_text_P(r, PSTR("] kPa (chamber "));
    reply_text_uint(r, chamber);
    reply_text_P(r, PSTR(")"));
}

static void do_pset(const request_t *rq, reply_t *r)
{
    static const char WHAT[] PROGMEM = "PSET target_kpa";
    decimal_t values[N_CHAMBERS];
    if (!expect_count(rq, r, N_CHAMBERS, WHAT))
        return;
    for (uint8_t i = 0; i < N_CHAMBERS; i++)
        if (!parse_number(rq->argv[i], &values[i], r, WHAT))
            return;
    if (refuse_if_latched(r, PSTR("PSET")))
        return;
    int32_t targets[N_CHAMBERS];
    for (uint8_t i = 0; i < N_CHAMBERS; i++) {
        if (decimal_below(&values[i], LIMIT_MIN_PRESSURE_KPA_E3 * 1000L) ||
            decimal_above(&values[i], LIMIT_MAX_PRESSURE_KPA_E3 * 1000L)) {
            pressure_limit_refusal(rq, r, (uint8_t)(i + 1));
            return;
        }
        targets[i] = decimal_round(&values[i], KPA_DECIMALS);
    }
    pressure_set_targets(targets);
    reply_ok(r);
    for (uint8_t i = 0; i < N_CHAMBERS; i++)
        reply_fixed(r, targets[i], KPA_DECIMALS);
}

static void do_pread(const request_t *rq, reply_t *r)
{
    if (!expect_count(rq, r, 0, PSTR("PREAD")) || refuse_if_sensor_fault(r))
        return;
    int32_t targets[N_CHAMBERS], readings[N_CHAMBERS];
    pressure_snapshot(targets, readings);
    reply_ok(r);
    for (uint8_t i = 0; i < N_CHAMBERS; i++)
        reply_fixed(r, readings[i], KPA_DECIMALS);
}

static void do_move(const request_t *rq, reply_t *r)
{
    static const char WHAT[] PROGMEM = "MOVE position_mm";
    decimal_t x;
    if (!expect_count(rq, r, 1, WHAT) || !parse_number(rq->argv[0], &x, r, WHAT) ||
        refuse_if_latched(r, PSTR("MOVE")))
        return;
    if (decimal_below(&x, LIMIT_STAGE_MIN_MM_E4 * 100L) ||
        decimal_above(&x, LIMIT_STAGE_MAX_MM_E4 * 100L)) {
        reply_error(r, ERR_LIMIT_EXCEEDED);
        reply_text_P(r, PSTR("stage target "));
        reply_text(r, rq->argv[0]);
        reply_text_P(r, PSTR(" mm outside the soft limits ["));
        reply_text_fixed(r, LIMIT_STAGE_MIN_MM_E4, MM_DECIMALS);
        reply_text_P(r, PSTR(", "));
        reply_text_fixed(r, LIMIT_STAGE_MAX_MM_E4, MM_DECIMALS);
        reply_text_P(r, PSTR("] mm"));
        return;
    }
    int32_t steps = decimal_divide_round(&x, MICROMM_PER_STEP);
    switch (stage_move(steps)) {
    case ERR_BUSY:
        refuse(r, ERR_BUSY, PSTR("stage is homing; wait until it finishes"));
        return;
    case ERR_NOT_HOMED:
        refuse(r, ERR_NOT_HOMED, PSTR("stage not homed: send HOME before an absolute move"));
        return;
    default:
        reply_ok(r);
        reply_fixed(r, steps * MM_E4_PER_STEP, MM_DECIMALS);
    }
}

static void do_home(const request_t *rq, reply_t *r)
{
    if (!expect_count(rq, r, 0, PSTR("HOME")) || refuse_if_latched(r, PSTR("HOME")))
        return;
    if (stage_home() == ERR_BUSY)
        refuse(r, ERR_BUSY, PSTR("stage is already homing"));
    else
        reply_ok(r);
}

static void do_sread(const request_t *rq, reply_t *r)
{
    if (!expect_count(rq, r, 0, PSTR("SREAD")))
        return;
    int32_t position, target;
    bool moving, homed;
    stage_snapshot(&position, &target, &moving, &homed);
    reply_ok(r);
    reply_fixed(r, position * MM_E4_PER_STEP, MM_DECIMALS);
    reply_fixed(r, target * MM_E4_PER_STEP, MM_DECIMALS);
    reply_uint(r, moving);
    reply_uint(r, homed);
}

static void do_vent(const request_t *rq, reply_t *r)
{
    if (!expect_count(rq, r, 0, PSTR("VENT")))
        return;
    safety_trip(LATCH_ESTOP);
    reply_ok(r);
}

static void do_reset(const request_t *rq, reply_t *r)
{
    if (!expect_count(rq, r, 0, PSTR("RESET")) || refuse_if_sensor_fault(r))
        return;
    safety_clear();
    reply_ok(r);
}

typedef struct {
    char verb[8];
    handler_t handler;
} verb_entry_t;

static const verb_entry_t VERBS[] PROGMEM = {
    {"VERSION", do_version}, {"LIMITS", do_limits}, {"STATUS", do_status},
    {"PSET", do_pset},       {"PREAD", do_pread},   {"MOVE", do_move},
    {"HOME", do_home},       {"SREAD", do_sread},   {"VENT", do_vent},
    {"RESET", do_reset},
};

void commands_execute(const request_t *rq, reply_t *r)
{
    reply_begin(r, rq->seq);
    handler_t handler = 0;
    for (uint8_t i = 0; i < sizeof VERBS / sizeof VERBS[0]; i++)
        if (strcmp_P(rq->verb, VERBS[i].verb) == 0)
            handler = (handler_t)pgm_read_word(&VERBS[i].handler);
    if (!handler) {
        reply_error(r, ERR_UNKNOWN_COMMAND);
        reply_text_P(r, PSTR("unknown command "));
        reply_text(r, rq->verb);
    } else if (steppers_control_stalled() && handler != do_vent) {
        /* the step interrupt has vented and stopped everything; the hardware watchdog
         * resets the board within 250 ms */
        refuse(r, ERR_INTERNAL, PSTR("control loop stalled"));
    } else {
        handler(rq, r);
    }
    reply_finish(r);
}
