/* Cutting the received byte stream into request lines, as the emulator's LineReader does:
 * a line is at most MAX_REQUEST_BYTES with its newline. A line that outgrows that before
 * its newline is reported once (LINE_OVERLONG) and dropped up to that newline. */
#ifndef LINE_H
#define LINE_H

#include <stdint.h>

#include "protocol.h"

typedef enum { LINE_NONE, LINE_READY, LINE_OVERLONG } line_event_t;

typedef struct {
    uint8_t len;       /* newline included once READY */
    uint8_t dropping;  /* discarding the rest of an over-long line */
    char text[MAX_REQUEST_BYTES + 1]; /* 96 characters and a newline: a 97-byte line is
                                          still seen whole, and refused by its length */
} line_t;

/* Feeds the received bytes; returns at the first complete or over-long line. */
line_event_t line_poll(line_t *line);

#endif
