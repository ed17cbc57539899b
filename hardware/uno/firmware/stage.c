/* Stage motion and homing: see stage.h. */
#include "stage.h"

#include <util/atomic.h>

#include "config.h"
#include "pins.h"
#include "protocol.h"

typedef enum {
    STAGE_IDLE,
    STAGE_MOVE,
    STAGE_RELEASE, /* homing started on the switch: +x until it opens */
    STAGE_BACKOFF, /* homing: STAGE_HOME_BACKOFF_STEPS further in +x */
    STAGE_SEEK,    /* homing: -x until the switch trips */
} stage_phase_t;

static volatile uint8_t phase;
static volatile int32_t position;
static volatile int32_t target;
static volatile bool homed;
static int32_t travel_left; /* steps a homing phase may still take */
static uint16_t rate;       /* steps/s */
static uint16_t accumulator;
static int8_t direction;

void stage_init(void)
{
    phase = STAGE_IDLE;
    homed = false;
}

/* Caller holds interrupts off (or is the step interrupt). */
static void begin(stage_phase_t next, int8_t dir, uint16_t steps_per_s, int32_t travel)
{
    phase = next;
    direction = dir;
    if (dir > 0)
        STAGE_DIR_PORT |= STAGE_DIR;
    else
        STAGE_DIR_PORT &= (uint8_t)~STAGE_DIR;
    rate = steps_per_s;
    accumulator = 0; /* the first step comes a few ticks after a DIR change */
    travel_left = travel;
}

static bool homing(void)
{
    return phase >= STAGE_RELEASE;
}

uint8_t stage_move(int32_t target_steps)
{
    uint8_t error = 0;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (homing()) {
            error = ERR_BUSY;
        } else if (!homed) {
            error = ERR_NOT_HOMED;
        } else {
            target = target_steps;
            if (target_steps == position)
                phase = STAGE_IDLE;
            else
                begin(STAGE_MOVE, target_steps > position ? 1 : -1, STAGE_SPEED_STEPS_S, 0);
        }
    }
    return error;
}

uint8_t stage_home(void)
{
    uint8_t error = 0;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (homing()) {
            error = ERR_BUSY;
        } else {
            homed = false;
            if (HOME_SWITCH_PRESSED())
                begin(STAGE_RELEASE, 1, STAGE_HOME_SPEED_STEPS_S, STAGE_HOME_RELEASE_MAX_STEPS);
            else
                begin(STAGE_SEEK, -1, STAGE_HOME_SPEED_STEPS_S, STAGE_HOME_MAX_STEPS);
        }
    }
    return error;
}

void stage_stop(void)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        phase = STAGE_IDLE;
        target = position;
    }
}

bool stage_busy(void)
{
    return phase != STAGE_IDLE;
}

void stage_snapshot(int32_t *position_steps, int32_t *target_steps, bool *moving, bool *is_homed)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        *position_steps = position;
        *target_steps = phase == STAGE_MOVE ? target : position;
        *moving = phase != STAGE_IDLE;
        *is_homed = homed;
    }
}

bool stage_tick(void)
{
    if (phase == STAGE_IDLE)
        return false;
    accumulator += rate;
    if (accumulator < STEP_TICK_HZ)
        return false;
    accumulator -= STEP_TICK_HZ;
    switch (phase) {
    case STAGE_MOVE:
        position += direction;
        if (position == target)
            phase = STAGE_IDLE;
        return true;
    case STAGE_RELEASE:
        if (!HOME_SWITCH_PRESSED())
            begin(STAGE_BACKOFF, 1, STAGE_HOME_SPEED_STEPS_S, STAGE_HOME_BACKOFF_STEPS);
        break;
    case STAGE_SEEK:
        if (HOME_SWITCH_PRESSED()) {
            position = 0;
            target = 0;
            homed = true;
            phase = STAGE_IDLE;
            return false;
        }
        break;
    default:
        break;
    }
    if (travel_left == 0) {
        if (phase == STAGE_BACKOFF)
            begin(STAGE_SEEK, -1, STAGE_HOME_SPEED_STEPS_S, STAGE_HOME_MAX_STEPS);
        else
            phase = STAGE_IDLE; /* the switch never changed: homing failed, still unhomed */
        return false;
    }
    travel_left--;
    position += direction;
    return true;
}
