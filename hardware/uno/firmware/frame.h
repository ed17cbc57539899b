/* Reading one request line: the framing rules of docs/protocol.md, checked in the order
 * hardware.protocol.decode_frame checks them so both firmwares name the same fault. */
#ifndef FRAME_H
#define FRAME_H

#include <stdbool.h>
#include <stdint.h>

#include "reply.h"

#define MAX_ARGS 4 /* arguments kept by pointer; more are counted (and refused) */

typedef struct {
    uint16_t seq;
    const char *verb;
    uint8_t argc;
    const char *argv[MAX_ARGS];
    const char *args_text; /* the arguments as sent (NUL-separated), for messages */
    uint8_t args_len;
} request_t;

/* Checks the line (newline included) without changing it. A broken line gets its
 * seq-0 error reply in *err and false; a good one sets rq->seq and returns true. */
bool frame_check(const char *line, uint8_t len, request_t *rq, reply_t *err);

/* Splits a line that passed frame_check() into its words, in place. */
void frame_split(char *line, uint8_t len, request_t *rq);

#endif
