/* Building one reply line: "<seq> OK <values...>*CC\n" or "<seq> ERR <code> <message>*CC\n".
 * Values are single words; an ERR message may hold spaces and is cut at
 * MAX_MESSAGE_CHARS. A reply that would outgrow the line is turned into ERR 9 INTERNAL, so
 * a firmware bug still answers with a well-formed line. */
#ifndef REPLY_H
#define REPLY_H

#include <avr/pgmspace.h>
#include <stdbool.h>
#include <stdint.h>

#include "protocol.h"

typedef struct {
    uint16_t seq;
    uint8_t len;
    uint8_t message_start; /* 0 while writing values, else where the message begins */
    bool overflow;
    uint8_t text[MAX_REPLY_BYTES];
} reply_t;

void reply_begin(reply_t *r, uint16_t seq);
void reply_ok(reply_t *r);
void reply_error(reply_t *r, uint8_t code); /* then reply_text*() for the message */

/* Values: each call adds one space-separated word. */
void reply_word_P(reply_t *r, PGM_P word);
void reply_uint(reply_t *r, uint32_t value);
void reply_fixed(reply_t *r, int32_t value, uint8_t decimals); /* value / 10^decimals */

/* Message text, appended as is. */
void reply_text(reply_t *r, const char *text);
void reply_text_P(reply_t *r, PGM_P text);
void reply_text_n(reply_t *r, const char *text, uint8_t len); /* NULs become spaces */
void reply_text_uint(reply_t *r, uint32_t value);
void reply_text_fixed(reply_t *r, int32_t value, uint8_t decimals);
void reply_text_hex2(reply_t *r, uint8_t value);

/* Appends "*CC\n"; returns the line's length. */
uint8_t reply_finish(reply_t *r);

#endif
