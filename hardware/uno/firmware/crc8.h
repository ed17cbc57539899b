/* The protocol's CRC-8 (docs/protocol.md, "CRC-8"). */
#ifndef CRC8_H
#define CRC8_H

#include <stdint.h>

uint8_t crc8(const uint8_t *data, uint8_t len);

#endif
