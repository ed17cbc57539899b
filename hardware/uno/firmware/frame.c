/* Request framing: see frame.h. */
#include "frame.h"

#include "crc8.h"

static bool is_hex_upper(char c)
{
    return (c >= '0' && c <= '9') || (c >= 'A' && c <= 'F');
}

static uint8_t hex_value(char c)
{
    return (uint8_t)(c <= '9' ? c - '0' : c - 'A' + 10);
}

/* The line's text: without its "\n" or "\r\n". */
static uint8_t text_length(const char *line, uint8_t len)
{
    len--; /* the newline */
    if (len && line[len - 1] == '\r')
        len--;
    return len;
}

static bool malformed(reply_t *err, PGM_P reason)
{
    reply_begin(err, 0);
    reply_error(err, ERR_MALFORMED);
    reply_text_P(err, reason);
    return false;
}

bool frame_check(const char *line, uint8_t len, request_t *rq, reply_t *err)
{
    if (len > MAX_REQUEST_BYTES) {
        malformed(err, PSTR("line of "));
        reply_text_uint(err, len);
        reply_text_P(err, PSTR(" bytes exceeds 96"));
        return false;
    }
    uint8_t n = text_length(line, len);
    for (uint8_t i = 0; i < n; i++) {
        uint8_t c = (uint8_t)line[i];
        if (c < 0x20 || c > 0x7E) {
            malformed(err, PSTR("non-printable byte 0x"));
            reply_text_hex2(err, c);
            reply_text_P(err, PSTR(" at column "));
            reply_text_uint(err, i);
            return false;
        }
    }
    int16_t star = -1;
    for (uint8_t i = 0; i < n; i++)
        if (line[i] == '*')
            star = i;
    if (star < 0)
        return malformed(err, PSTR("no checksum field (truncated line?)"));
    uint8_t body = (uint8_t)star;
    if (n - body - 1 != 2 || !is_hex_upper(line[body + 1]) || !is_hex_upper(line[body + 2]))
        return malformed(err, PSTR("checksum field is not two upper-case hex digits "
                                   "(truncated line?)"));
    uint8_t said = (uint8_t)(hex_value(line[body + 1]) << 4 | hex_value(line[body + 2]));
    uint8_t computed = crc8((const uint8_t *)line, body);
    if (said != computed) {
        reply_begin(err, 0);
        reply_error(err, ERR_CHECKSUM);
        reply_text_P(err, PSTR("checksum mismatch: line says "));
        reply_text_hex2(err, said);
        reply_text_P(err, PSTR(", computed "));
        reply_text_hex2(err, computed);
        return false;
    }
    uint8_t words = 1;
    for (uint8_t i = 0; i < body; i++) {
        bool empty = line[i] == ' ' && (i == 0 || line[i - 1] == ' ');
        if (line[i] == '*' || empty || (line[i] == ' ' && i == body - 1))
            return malformed(err, PSTR("empty field or stray asterisk"));
        words += line[i] == ' ';
    }
    if (body == 0)
        return malformed(err, PSTR("empty field or stray asterisk"));
    if (words < 2)
        return malformed(err, PSTR("no command word after the sequence number"));
    uint32_t seq = 0;
    uint8_t i = 0;
    for (; line[i] != ' '; i++) {
        char c = line[i];
        if (c < '0' || c > '9' || seq > SEQ_MAX) {
            seq = SEQ_MAX + 1;
            break;
        }
        seq = seq * 10 + (uint8_t)(c - '0');
    }
    if (seq > SEQ_MAX) {
        uint8_t end = 0;
        while (line[end] != ' ')
            end++;
        malformed(err, PSTR("sequence number '"));
        reply_text_n(err, line, end);
        reply_text_P(err, PSTR("' is not an integer in 0..9999"));
        return false;
    }
    if (seq == 0)
        return malformed(err, PSTR("request sequence number 0 is reserved for error replies"));
    rq->seq = (uint16_t)seq;
    return true;
}

void frame_split(char *line, uint8_t len, request_t *rq)
{
    uint8_t body = text_length(line, len) - 3; /* "*CC" */
    line[body] = '\0';
    uint8_t word = 0;
    rq->argc = 0;
    rq->args_text = line + body;
    for (uint8_t i = 0; i <= body; i++) {
        if (i != body && line[i] != ' ')
            continue;
        line[i] = '\0';
        word++;
        if (i == body)
            break;
        const char *next = line + i + 1;
        if (word == 1) {
            rq->verb = next;
        } else {
            if (rq->argc == 0)
                rq->args_text = next;
            if (rq->argc < MAX_ARGS)
                rq->argv[rq->argc] = next;
            rq->argc++;
        }
    }
    rq->args_len = (uint8_t)(line + body - rq->args_text);
}
