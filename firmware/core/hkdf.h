/* HKDF-SHA256 (RFC 5869): extract and expand. An empty salt is 32 zero bytes (RFC 5869 2.2). */
#ifndef CHAOS_PATROL_HKDF_H
#define CHAOS_PATROL_HKDF_H

#include <stdint.h>

/* Derive okm_len (<= 255 * 32) bytes into okm. Returns 0, or -1 if okm_len is too large. */
int hkdf_sha256(const uint8_t *salt, uint16_t salt_len, const uint8_t *ikm, uint16_t ikm_len,
                const uint8_t *info, uint16_t info_len, uint8_t *okm, uint16_t okm_len);

#endif
