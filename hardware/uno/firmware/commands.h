/* The verbs of protocol version 2 and their replies. TICK is not one of them: it exists
 * only on the emulator, so this firmware answers it ERR 3 UNKNOWN_COMMAND. */
#ifndef COMMANDS_H
#define COMMANDS_H

#include "frame.h"
#include "reply.h"

/* Acts on one decoded request and writes its (finished) reply. */
void commands_execute(const request_t *rq, reply_t *r);

#endif
