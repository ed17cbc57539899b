/* The fixed-rate control loop: Timer1 compare interrupt at CONTROL_HZ. It runs with
 * interrupts re-enabled (the step and serial interrupts may nest inside it), and the
 * main loop, which parses requests, can never delay it. Also the firmware's clock. */
#ifndef CONTROL_H
#define CONTROL_H

#include <stdint.h>

void control_init(void);
uint32_t control_ticks(void);    /* control periods since power-up */
uint32_t control_clock_ms(void); /* ms since power-up (clock_s in STATUS) */

#endif
