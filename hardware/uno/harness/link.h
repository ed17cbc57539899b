/* The serial link: simavr's uart_pty part makes the pseudo-terminal the host opens. The
 * harness takes the pty's own name (uart_pty also points the shared /tmp/simavr-uart0
 * link at it, which parallel runs would fight over; the harness removes that link again).
 * Bytes from the host go through a queue into the UART at the line's byte rate, as a real
 * USB-serial chip delivers them, so the UART's 64-byte FIFO never overflows. */
#ifndef LINK_H
#define LINK_H

#include <stddef.h>
#include <stdint.h>

#include <sim_avr.h>
#include <uart_pty.h>

#define LINK_QUEUE_BYTES 4096

typedef struct {
    uart_pty_t pty;
    avr_irq_t *uart_input;
    uint8_t queue[LINK_QUEUE_BYTES];
    size_t head, tail;
    uint64_t next_byte_cycle;
    uint64_t byte_cycles;
    uint64_t dropped;
} link_t;

/* Opens the pty and connects it to UART0; returns the pty's device path. */
const char *link_open(link_t *l, avr_t *avr);
/* Moves host bytes towards the UART; call often (every few tens of microseconds). */
void link_service(link_t *l, avr_t *avr, uint64_t now_cycle);
void link_close(link_t *l);

#endif
