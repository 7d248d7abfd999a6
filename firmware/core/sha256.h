/* SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), streaming, no malloc. The round
 * constants are a const table of 256 bytes (SHA256_ROM as AES128_ROM in aes128.h). */
#ifndef CHAOS_PATROL_SHA256_H
#define CHAOS_PATROL_SHA256_H

#include <stdint.h>

#define SHA256_BYTES 32
#define SHA256_BLOCK 64

typedef struct {
    uint32_t h[8];
    uint32_t bytes_lo;               /* message length in bytes (up to 2^32 - 1) */
    uint8_t buf[SHA256_BLOCK];
    uint8_t used;
} sha256_ctx_t;

void sha256_init(sha256_ctx_t *ctx);
void sha256_update(sha256_ctx_t *ctx, const uint8_t *data, uint16_t len);
void sha256_final(sha256_ctx_t *ctx, uint8_t out[SHA256_BYTES]);

typedef struct {
    sha256_ctx_t inner;
    uint8_t key_pad[SHA256_BLOCK];   /* key XOR opad, for the outer hash */
} hmac_sha256_ctx_t;

void hmac_sha256_init(hmac_sha256_ctx_t *ctx, const uint8_t *key, uint16_t key_len);
void hmac_sha256_update(hmac_sha256_ctx_t *ctx, const uint8_t *data, uint16_t len);
void hmac_sha256_final(hmac_sha256_ctx_t *ctx, uint8_t out[SHA256_BYTES]);

#endif
