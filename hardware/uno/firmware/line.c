/* Request lines from the UART: see line.h. */
#include "line.h"

#include "uart.h"

line_event_t line_poll(line_t *line)
{
    uint8_t byte;
    if (line->len && line->text[line->len - 1] == '\n')
        line->len = 0; /* the previous line was handed out */
    while (uart_read(&byte)) {
        if (line->dropping) {
            if (byte == '\n')
                line->dropping = 0;
            continue;
        }
        if (byte == '\n') {
            line->text[line->len++] = '\n';
            return LINE_READY;
        }
        if (line->len == MAX_REQUEST_BYTES) {
            line->len = 0;
            line->dropping = 1;
            return LINE_OVERLONG;
        }
        line->text[line->len++] = (char)byte;
    }
    return LINE_NONE;
}
