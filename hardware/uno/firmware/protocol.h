/* Constants of the wire protocol (docs/protocol.md, version 2). */
#ifndef PROTOCOL_H
#define PROTOCOL_H

#define MAX_REQUEST_BYTES 96 /* newline included */
#define MAX_REPLY_BYTES 192
#define MAX_MESSAGE_CHARS 120 /* an ERR message, as hardware.protocol.Reply.error bounds it */
#define SEQ_MAX 9999

enum error_code {
    ERR_CHECKSUM = 1,
    ERR_MALFORMED = 2,
    ERR_UNKNOWN_COMMAND = 3,
    ERR_BAD_ARGUMENT = 4,
    ERR_LIMIT_EXCEEDED = 5,
    ERR_ESTOP_LATCHED = 6,
    ERR_BUSY = 7,
    ERR_NOT_HOMED = 8,
    ERR_INTERNAL = 9,
    ERR_SENSOR_FAULT = 10,
};

#endif
