/* The control loop and the clock: see control.h. */
#include "control.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"
#include "pins.h"
#include "pressure.h"
#include "safety.h"
#include "steppers.h"

#define TIMER1_PRESCALE 64UL
#define TIMER1_COUNTS (RIG_F_CPU_HZ / TIMER1_PRESCALE / CONTROL_HZ) /* 2500: 4 us each */

static volatile uint32_t ticks;
static volatile bool running;

void control_init(void)
{
    DDRB |= LOOP_PIN;
    TCCR1A = 0;
    TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10); /* CTC on OCR1A, clk/64 */
    OCR1A = (uint16_t)(TIMER1_COUNTS - 1);
    TIMSK1 = _BV(OCIE1A);
}

uint32_t control_ticks(void)
{
    uint32_t now;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { now = ticks; }
    return now;
}

uint32_t control_clock_ms(void)
{
    uint32_t periods;
    uint16_t counts;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        periods = ticks;
        counts = TCNT1;
        /* the compare fired but its interrupt has not run yet */
        if ((TIFR1 & _BV(OCF1A)) && counts < TIMER1_COUNTS / 2)
            periods++;
    }
    return periods * (1000UL / CONTROL_HZ) +
           (uint32_t)counts * 1000UL / (RIG_F_CPU_HZ / TIMER1_PRESCALE);
}

ISR(TIMER1_COMPA_vect, ISR_NOBLOCK)
{
    if (running) /* the previous step overran its period: never nest a control step */
        return;
    running = true;
    PORTB |= LOOP_PIN;
    ticks++;
    steppers_control_alive();
    if (pressure_sample())
        safety_trip(LATCH_SENSOR); /* it cannot regulate blind */
    pressure_regulate();
    safety_control_step();
    PORTB &= (uint8_t)~LOOP_PIN;
    running = false;
}
