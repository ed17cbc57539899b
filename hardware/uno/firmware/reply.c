/* Reply lines: see reply.h. */
#include "reply.h"

#include "crc8.h"

#define TRAILER_BYTES 4 /* "*CC\n" */

static const char HEX_DIGITS[] PROGMEM = "0123456789ABCDEF";

static void put(reply_t *r, char c)
{
    uint8_t limit = MAX_REPLY_BYTES - TRAILER_BYTES;
    if (r->message_start && r->message_start + MAX_MESSAGE_CHARS < limit)
        limit = (uint8_t)(r->message_start + MAX_MESSAGE_CHARS);
    if (r->len >= limit) {
        if (!r->message_start)
            r->overflow = true; /* a value cut short would be wrong: answer INTERNAL */
        return;
    }
    r->text[r->len++] = (uint8_t)c;
}

static void put_uint(reply_t *r, uint32_t value)
{
    char digits[10];
    uint8_t n = 0;
    do {
        digits[n++] = (char)('0' + value % 10);
        value /= 10;
    } while (value);
    while (n)
        put(r, digits[--n]);
}

static void put_fixed(reply_t *r, int32_t value, uint8_t decimals)
{
    uint32_t magnitude = value < 0 ? (uint32_t)(-value) : (uint32_t)value;
    uint32_t scale = 1;
    for (uint8_t i = 0; i < decimals; i++)
        scale *= 10;
    if (value < 0)
        put(r, '-');
    put_uint(r, magnitude / scale);
    if (!decimals)
        return;
    put(r, '.');
    uint32_t fraction = magnitude % scale;
    for (scale /= 10; scale; scale /= 10) {
        put(r, (char)('0' + fraction / scale));
        fraction %= scale;
    }
}

void reply_begin(reply_t *r, uint16_t seq)
{
    r->seq = seq;
    r->len = 0;
    r->message_start = 0;
    r->overflow = false;
    put_uint(r, seq);
}

void reply_ok(reply_t *r)
{
    reply_word_P(r, PSTR("OK"));
}

void reply_error(reply_t *r, uint8_t code)
{
    reply_word_P(r, PSTR("ERR"));
    reply_uint(r, code);
    put(r, ' ');
    r->message_start = r->len;
}

void reply_word_P(reply_t *r, PGM_P word)
{
    put(r, ' ');
    reply_text_P(r, word);
}

void reply_uint(reply_t *r, uint32_t value)
{
    put(r, ' ');
    put_uint(r, value);
}

void reply_fixed(reply_t *r, int32_t value, uint8_t decimals)
{
    put(r, ' ');
    put_fixed(r, value, decimals);
}

void reply_text(reply_t *r, const char *text)
{
    while (*text)
        put(r, *text++);
}

void reply_text_P(reply_t *r, PGM_P text)
{
    char c;
    while ((c = (char)pgm_read_byte(text++)))
        put(r, c);
}

void reply_text_n(reply_t *r, const char *text, uint8_t len)
{
    for (uint8_t i = 0; i < len; i++)
        put(r, text[i] ? text[i] : ' ');
}

void reply_text_uint(reply_t *r, uint32_t value)
{
    put_uint(r, value);
}

void reply_text_fixed(reply_t *r, int32_t value, uint8_t decimals)
{
    put_fixed(r, value, decimals);
}

void reply_text_hex2(reply_t *r, uint8_t value)
{
    put(r, (char)pgm_read_byte(&HEX_DIGITS[value >> 4]));
    put(r, (char)pgm_read_byte(&HEX_DIGITS[value & 0x0F]));
}

uint8_t reply_finish(reply_t *r)
{
    if (r->overflow) {
        uint16_t seq = r->seq;
        reply_begin(r, seq);
        reply_error(r, ERR_INTERNAL);
        reply_text_P(r, PSTR("reply longer than the line allows"));
    }
    if (r->message_start) /* a message cut at a space must not end in one */
        while (r->len > r->message_start && r->text[r->len - 1] == ' ')
            r->len--;
    uint8_t crc = crc8(r->text, r->len);
    /* put() kept TRAILER_BYTES free */
    r->text[r->len++] = '*';
    r->text[r->len++] = (uint8_t)pgm_read_byte(&HEX_DIGITS[crc >> 4]);
    r->text[r->len++] = (uint8_t)pgm_read_byte(&HEX_DIGITS[crc & 0x0F]);
    r->text[r->len++] = '\n';
    return r->len;
}
