/* AES-128-CCM (RFC 3610, NIST SP 800-38C): seal and open with a constant-time tag check.
 *
 * General enough for the published test vectors (nonce 7..13 bytes, tag 4..16 bytes, AAD up
 * to 65279 bytes, message up to 65535 bytes); link protocol v2 uses a 13-byte nonce (L = 2)
 * and a 4-byte tag (M = 4). No allocation; the caller's buffers only. */
#ifndef CHAOS_PATROL_CCM_H
#define CHAOS_PATROL_CCM_H

#include <stdint.h>
#include "aes128.h"

/* Encrypt len bytes of in to out (may alias) and write the tag_len-byte tag to tag.
 * Returns 0, or -1 for unsupported lengths. */
int ccm_seal(const aes128_ctx_t *ctx, const uint8_t *nonce, uint8_t nonce_len,
             const uint8_t *aad, uint16_t aad_len, const uint8_t *in, uint16_t len,
             uint8_t *out, uint8_t *tag, uint8_t tag_len);

/* Verify tag and decrypt len bytes of in to out (may alias). Returns 0 if the tag verifies;
 * -1 otherwise, and then out is zeroed (no unauthenticated plaintext escapes). */
int ccm_open(const aes128_ctx_t *ctx, const uint8_t *nonce, uint8_t nonce_len,
             const uint8_t *aad, uint16_t aad_len, const uint8_t *in, uint16_t len,
             uint8_t *out, const uint8_t *tag, uint8_t tag_len);

#endif
