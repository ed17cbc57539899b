/* The pty bridge: see link.h. */
#include "link.h"

#include <limits.h>
#include <string.h>
#include <unistd.h>

#include <avr_uart.h>
#include <sim_irq.h>

#include "../rig.h"

/* Exported by simavr 1.6's uart_pty.c but missing from its header: moves the bytes the
 * pty thread has read into the part's output irq (here: into our queue). */
avr_cycle_count_t uart_pty_flush_timer(avr_t *avr, avr_cycle_count_t when, void *param);

#define SHARED_LINK "/tmp/simavr-uart0"
/* simavr paces received bytes at 11 bits each (it counts a parity bit even without one):
 * at the firmware's 117647 baud that is 93.5 us; a little slower keeps its FIFO empty. */
#define BYTE_SECONDS (11.5 / 117647.0)

static void on_host_byte(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    link_t *l = param;
    size_t next = (l->head + 1) % LINK_QUEUE_BYTES;
    if (next == l->tail) {
        l->dropped++;
        return;
    }
    l->queue[l->head] = (uint8_t)value;
    l->head = next;
}

const char *link_open(link_t *l, avr_t *avr)
{
    memset(l, 0, sizeof *l);
    uart_pty_init(avr, &l->pty);
    uart_pty_connect(&l->pty, '0');
    char target[PATH_MAX];
    ssize_t n = readlink(SHARED_LINK, target, sizeof target - 1);
    if (n > 0) {
        target[n] = '\0';
        if (strcmp(target, l->pty.pty.slavename) == 0)
            unlink(SHARED_LINK);
    }
    /* interpose the queue between the pty and the UART */
    l->uart_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_unconnect_irq(l->pty.irq + IRQ_UART_PTY_BYTE_OUT, l->uart_input);
    avr_irq_register_notify(l->pty.irq + IRQ_UART_PTY_BYTE_OUT, on_host_byte, l);
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_POOL_SLEEP; /* the harness paces time itself */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    l->byte_cycles = (uint64_t)(BYTE_SECONDS * avr->frequency);
    return l->pty.pty.slavename;
}

void link_service(link_t *l, avr_t *avr, uint64_t now_cycle)
{
    l->pty.xon = 1; /* the queue takes whatever the pty thread has read */
    uart_pty_flush_timer(avr, 0, &l->pty);
    if (l->head == l->tail || now_cycle < l->next_byte_cycle)
        return;
    avr_raise_irq(l->uart_input, l->queue[l->tail]);
    l->tail = (l->tail + 1) % LINK_QUEUE_BYTES;
    l->next_byte_cycle = now_cycle + l->byte_cycles;
}

void link_close(link_t *l)
{
    /* not uart_pty_stop(): simavr 1.6's pty thread ignores the signal it sends and the join
     * never returns; closing the master ends the host's side, exit ends the thread */
    close(l->pty.pty.s);
}
