/* Consistent Overhead Byte Stuffing for frames shorter than 254 bytes (one code byte). */
#ifndef CHAOS_PATROL_COBS_H
#define CHAOS_PATROL_COBS_H

#include <stdint.h>

/* Encode n (< 254) bytes of in into out (n + 1 bytes, no zero); returns the length. */
uint8_t cobs_encode(const uint8_t *in, uint8_t n, uint8_t *out);

/* Decode a block (the bytes between two 0x00) into out; returns the length or -1. */
int16_t cobs_decode(const uint8_t *in, uint8_t n, uint8_t *out);

#endif
