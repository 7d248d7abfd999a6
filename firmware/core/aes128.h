/* AES-128 encryption (FIPS-197), the block cipher under AES-CCM. Portable C99, no malloc.
 *
 * Only the forward cipher: CCM needs nothing else. The S-box is a const table of 256 bytes;
 * on an AVR build define AES128_ROM (e.g. -DAES128_ROM=__flash with -std=gnu99) to keep it in
 * flash instead of RAM. */
#ifndef CHAOS_PATROL_AES128_H
#define CHAOS_PATROL_AES128_H

#include <stdint.h>

#define AES128_KEY_BYTES 16
#define AES128_BLOCK_BYTES 16

typedef struct {
    uint8_t round_key[176];          /* 11 round keys of 16 bytes */
} aes128_ctx_t;

/* Expand a 16-byte key. */
void aes128_init(aes128_ctx_t *ctx, const uint8_t key[AES128_KEY_BYTES]);

/* Encrypt one block; in and out may be the same buffer. */
void aes128_encrypt(const aes128_ctx_t *ctx, const uint8_t in[AES128_BLOCK_BYTES],
                    uint8_t out[AES128_BLOCK_BYTES]);

#endif
