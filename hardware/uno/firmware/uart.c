/* Interrupt-driven USART0: see uart.h. */
#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"

#define RX_SIZE 128 /* > one request line, so a reply's EEPROM write cannot lose bytes */
#define TX_SIZE 256 /* > the longest reply, so a reply never waits on the ring */

static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail; /* uint8_t wraps at 256 = TX_SIZE */

void uart_init(void)
{
    /* U2X: UBRR 16 gives 117647 baud at 16 MHz (2.1 % fast, inside the 8N1 tolerance),
     * what the Arduino core uses too. */
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)(RIG_F_CPU_HZ / (8UL * RIG_UART_BAUD) - 1UL);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

ISR(USART_RX_vect)
{
    uint8_t status = UCSR0A; /* the error flags belong to the byte still in UDR0 */
    uint8_t byte = UDR0;
    if (status & (_BV(FE0) | _BV(DOR0)))
        byte = UART_BAD_BYTE;
    uint8_t next = (uint8_t)((rx_head + 1) % RX_SIZE);
    if (next != rx_tail) { /* full: the byte is lost and the line fails its CRC */
        rx_buf[rx_head] = byte;
        rx_head = next;
    }
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail++];
}

bool uart_rx_pending(void)
{
    return rx_head != rx_tail;
}

bool uart_read(uint8_t *byte)
{
    if (rx_head == rx_tail)
        return false;
    *byte = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1) % RX_SIZE);
    return true;
}

void uart_write(const uint8_t *data, uint8_t len)
{
    for (uint8_t i = 0; i < len; i++) {
        while ((uint8_t)(tx_head + 1) == tx_tail)
            ; /* ring full: the UDRE interrupt makes room */
        tx_buf[tx_head] = data[i];
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
        {
            tx_head++;
            UCSR0B |= _BV(UDRIE0);
        }
    }
}
