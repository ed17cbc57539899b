/* The serial link: 115200 8N1, a receive ring filled by the RX interrupt and a transmit
 * ring drained by the UDRE interrupt, so neither parsing nor replying ever waits on a byte
 * time and the control loop (a timer interrupt) is never held up by the link. */
#ifndef UART_H
#define UART_H

#include <stdbool.h>
#include <stdint.h>

/* A received byte that arrived with a framing or overrun error is stored as this value,
 * which the framing layer rejects as a non-printable byte. */
#define UART_BAD_BYTE 0x00

void uart_init(void);
/* Next received byte into *byte; false when none is waiting. */
bool uart_read(uint8_t *byte);
bool uart_rx_pending(void);
/* Queue bytes for sending; waits only while the transmit ring is full. */
void uart_write(const uint8_t *data, uint8_t len);

#endif
