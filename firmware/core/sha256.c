/* SHA-256 (FIPS 180-4 section 6.2) and HMAC (RFC 2104). */
#include "sha256.h"

#ifndef SHA256_ROM
#define SHA256_ROM
#endif

static const SHA256_ROM uint32_t k256[64] = {
    0x428a2f98ul, 0x71374491ul, 0xb5c0fbcful, 0xe9b5dba5ul, 0x3956c25bul, 0x59f111f1ul,
    0x923f82a4ul, 0xab1c5ed5ul, 0xd807aa98ul, 0x12835b01ul, 0x243185beul, 0x550c7dc3ul,
    0x72be5d74ul, 0x80deb1feul, 0x9bdc06a7ul, 0xc19bf174ul, 0xe49b69c1ul, 0xefbe4786ul,
    0x0fc19dc6ul, 0x240ca1ccul, 0x2de92c6ful, 0x4a7484aaul, 0x5cb0a9dcul, 0x76f988daul,
    0x983e5152ul, 0xa831c66dul, 0xb00327c8ul, 0xbf597fc7ul, 0xc6e00bf3ul, 0xd5a79147ul,
    0x06ca6351ul, 0x14292967ul, 0x27b70a85ul, 0x2e1b2138ul, 0x4d2c6dfcul, 0x53380d13ul,
    0x650a7354ul, 0x766a0abbul, 0x81c2c92eul, 0x92722c85ul, 0xa2bfe8a1ul, 0xa81a664bul,
    0xc24b8b70ul, 0xc76c51a3ul, 0xd192e819ul, 0xd6990624ul, 0xf40e3585ul, 0x106aa070ul,
    0x19a4c116ul, 0x1e376c08ul, 0x2748774cul, 0x34b0bcb5ul, 0x391c0cb3ul, 0x4ed8aa4aul,
    0x5b9cca4ful, 0x682e6ff3ul, 0x748f82eeul, 0x78a5636ful, 0x84c87814ul, 0x8cc70208ul,
    0x90befffaul, 0xa4506cebul, 0xbef9a3f7ul, 0xc67178f2ul,
};

/* 32-bit rotations on an 8-bit CPU: whole bytes by moving them, the rest bit by bit (a
 * plain (x >> n) | (x << (32 - n)) costs two n-step shift loops with avr-gcc). */
static uint32_t rotr8(uint32_t x)
{
    return (x >> 8) | (x << 24);
}

static uint32_t rotr1(uint32_t x)
{
    return (x >> 1) | (x << 31);
}

static uint32_t rotl1(uint32_t x)
{
    return (x << 1) | (x >> 31);
}

static uint32_t rotr(uint32_t x, uint8_t n)
{
    uint8_t bits;
    while (n >= 8) {
        x = rotr8(x);
        n = (uint8_t)(n - 8);
    }
    if (n > 4) {                      /* 5..7 right = one byte right, 3..1 left */
        x = rotr8(x);
        for (bits = (uint8_t)(8 - n); bits; bits--)
            x = rotl1(x);
    } else {
        for (bits = n; bits; bits--)
            x = rotr1(x);
    }
    return x;
}

#define ROTR(x, n) rotr((x), (n))

static void sha256_block(sha256_ctx_t *ctx)
{
    uint32_t w[16];
    uint32_t a = ctx->h[0], b = ctx->h[1], c = ctx->h[2], d = ctx->h[3];
    uint32_t e = ctx->h[4], f = ctx->h[5], g = ctx->h[6], h = ctx->h[7];
    uint8_t t;
    for (t = 0; t < 16; t++)
        w[t] = ((uint32_t)ctx->buf[4 * t] << 24) | ((uint32_t)ctx->buf[4 * t + 1] << 16) |
               ((uint32_t)ctx->buf[4 * t + 2] << 8) | (uint32_t)ctx->buf[4 * t + 3];
    for (t = 0; t < 64; t++) {
        uint32_t t1, t2, wt;
        if (t < 16) {
            wt = w[t];
        } else {                             /* message schedule in a 16-word ring */
            uint32_t w15 = w[(t + 1) & 15], w2 = w[(t + 14) & 15];
            uint32_t s0 = ROTR(w15, 7) ^ ROTR(w15, 18) ^ (w15 >> 3);
            uint32_t s1 = ROTR(w2, 17) ^ ROTR(w2, 19) ^ (w2 >> 10);
            wt = w[t & 15] = w[t & 15] + s0 + w[(t + 9) & 15] + s1;
        }
        t1 = h + (ROTR(e, 6) ^ ROTR(e, 11) ^ ROTR(e, 25)) + ((e & f) ^ (~e & g)) + k256[t] + wt;
        t2 = (ROTR(a, 2) ^ ROTR(a, 13) ^ ROTR(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        h = g; g = f; f = e; e = d + t1;
        d = c; c = b; b = a; a = t1 + t2;
    }
    ctx->h[0] += a; ctx->h[1] += b; ctx->h[2] += c; ctx->h[3] += d;
    ctx->h[4] += e; ctx->h[5] += f; ctx->h[6] += g; ctx->h[7] += h;
}

void sha256_init(sha256_ctx_t *ctx)
{
    ctx->h[0] = 0x6a09e667ul; ctx->h[1] = 0xbb67ae85ul; ctx->h[2] = 0x3c6ef372ul;
    ctx->h[3] = 0xa54ff53aul; ctx->h[4] = 0x510e527ful; ctx->h[5] = 0x9b05688cul;
    ctx->h[6] = 0x1f83d9abul; ctx->h[7] = 0x5be0cd19ul;
    ctx->bytes_lo = 0;
    ctx->used = 0;
}

void sha256_update(sha256_ctx_t *ctx, const uint8_t *data, uint16_t len)
{
    uint16_t i;
    for (i = 0; i < len; i++) {
        ctx->buf[ctx->used++] = data[i];
        if (ctx->used == SHA256_BLOCK) {
            sha256_block(ctx);
            ctx->used = 0;
        }
    }
    ctx->bytes_lo += len;
}

void sha256_final(sha256_ctx_t *ctx, uint8_t out[SHA256_BYTES])
{
    uint32_t bits_hi = ctx->bytes_lo >> 29, bits_lo = ctx->bytes_lo << 3;
    uint8_t i;
    ctx->buf[ctx->used++] = 0x80;
    if (ctx->used > 56) {
        while (ctx->used < SHA256_BLOCK)
            ctx->buf[ctx->used++] = 0;
        sha256_block(ctx);
        ctx->used = 0;
    }
    while (ctx->used < 56)
        ctx->buf[ctx->used++] = 0;
    for (i = 0; i < 4; i++) {
        ctx->buf[56 + i] = (uint8_t)(bits_hi >> (24 - 8 * i));
        ctx->buf[60 + i] = (uint8_t)(bits_lo >> (24 - 8 * i));
    }
    sha256_block(ctx);
    for (i = 0; i < 32; i++)
        out[i] = (uint8_t)(ctx->h[i >> 2] >> (24 - 8 * (i & 3)));
}

void hmac_sha256_init(hmac_sha256_ctx_t *ctx, const uint8_t *key, uint16_t key_len)
{
    uint8_t k[SHA256_BLOCK];
    uint8_t i;
    for (i = 0; i < SHA256_BLOCK; i++)
        k[i] = 0;
    if (key_len > SHA256_BLOCK) {
        sha256_init(&ctx->inner);
        sha256_update(&ctx->inner, key, key_len);
        sha256_final(&ctx->inner, k);
    } else {
        for (i = 0; i < key_len; i++)
            k[i] = key[i];
    }
    for (i = 0; i < SHA256_BLOCK; i++) {
        ctx->key_pad[i] = (uint8_t)(k[i] ^ 0x5c);
        k[i] ^= 0x36;
    }
    sha256_init(&ctx->inner);
    sha256_update(&ctx->inner, k, SHA256_BLOCK);
}

void hmac_sha256_update(hmac_sha256_ctx_t *ctx, const uint8_t *data, uint16_t len)
{
    sha256_update(&ctx->inner, data, len);
}

void hmac_sha256_final(hmac_sha256_ctx_t *ctx, uint8_t out[SHA256_BYTES])
{
    uint8_t inner[SHA256_BYTES];
    sha256_final(&ctx->inner, inner);
    sha256_init(&ctx->inner);
    sha256_update(&ctx->inner, ctx->key_pad, SHA256_BLOCK);
    sha256_update(&ctx->inner, inner, SHA256_BYTES);
    sha256_final(&ctx->inner, out);
}
