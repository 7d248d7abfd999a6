/* AES-128-CCM: CBC-MAC over B0 | encoded AAD | message, CTR encryption with A_i blocks. */
#include "ccm.h"

static int ccm_check(uint8_t nonce_len, uint16_t aad_len, uint8_t tag_len)
{
    if (nonce_len < 7 || nonce_len > 13 || tag_len < 4 || tag_len > 16 || (tag_len & 1))
        return -1;
    if (aad_len >= 0xFF00u)
        return -1;
    return 0;
}

/* counter block A_i: flags = L - 1, nonce, counter i big-endian in the last L bytes */
static void ccm_ctr_block(uint8_t a[16], const uint8_t *nonce, uint8_t nonce_len, uint16_t i)
{
    uint8_t L = (uint8_t)(15 - nonce_len), k;
    a[0] = (uint8_t)(L - 1);
    for (k = 0; k < nonce_len; k++)
        a[1 + k] = nonce[k];
    for (k = (uint8_t)(1 + nonce_len); k < 16; k++)
        a[k] = 0;
    a[14] = (uint8_t)(i >> 8);
    a[15] = (uint8_t)i;
}

static void ccm_mac(const aes128_ctx_t *ctx, const uint8_t *nonce, uint8_t nonce_len,
                    const uint8_t *aad, uint16_t aad_len, const uint8_t *msg, uint16_t len,
                    uint8_t tag_len, uint8_t x[16])
{
    uint8_t L = (uint8_t)(15 - nonce_len), k, pos;
    uint16_t i;
    /* B0: flags (Adata, M', L'), nonce, message length big-endian */
    x[0] = (uint8_t)((aad_len ? 0x40 : 0) | (((tag_len - 2) / 2) << 3) | (L - 1));
    for (k = 0; k < nonce_len; k++)
        x[1 + k] = nonce[k];
    for (k = (uint8_t)(1 + nonce_len); k < 14; k++)
        x[k] = 0;
    x[14] = (uint8_t)(len >> 8);
    x[15] = (uint8_t)len;
    aes128_encrypt(ctx, x, x);
    if (aad_len) {                           /* 2-byte length, then the AAD, zero padded */
        x[0] ^= (uint8_t)(aad_len >> 8);
        x[1] ^= (uint8_t)aad_len;
        pos = 2;
        for (i = 0; i < aad_len; i++) {
            x[pos++] ^= aad[i];
            if (pos == 16) {
                aes128_encrypt(ctx, x, x);
                pos = 0;
            }
        }
        if (pos)
            aes128_encrypt(ctx, x, x);
    }
    pos = 0;
    for (i = 0; i < len; i++) {
        x[pos++] ^= msg[i];
        if (pos == 16) {
            aes128_encrypt(ctx, x, x);
            pos = 0;
        }
    }
    if (pos)
        aes128_encrypt(ctx, x, x);
}

static void ccm_ctr(const aes128_ctx_t *ctx, const uint8_t *nonce, uint8_t nonce_len,
                    const uint8_t *in, uint16_t len, uint8_t *out)
{
    uint8_t a[16], s[16];
    uint16_t i, block = 1;
    uint8_t pos = 16;
    for (i = 0; i < len; i++) {
        if (pos == 16) {
            ccm_ctr_block(a, nonce, nonce_len, block++);
            aes128_encrypt(ctx, a, s);
            pos = 0;
        }
        out[i] = (uint8_t)(in[i] ^ s[pos++]);
    }
}

static void ccm_tag_mask(const aes128_ctx_t *ctx, const uint8_t *nonce, uint8_t nonce_len,
                         uint8_t s0[16])
{
    uint8_t a[16];
    ccm_ctr_block(a, nonce, nonce_len, 0);
    aes128_encrypt(ctx, a, s0);
}

int ccm_seal(const aes128_ctx_t *ctx, const uint8_t *nonce, uint8_t nonce_len,
             const uint8_t *aad, uint16_t aad_len, const uint8_t *in, uint16_t len,
             uint8_t *out, uint8_t *tag, uint8_t tag_len)
{
    uint8_t x[16], s0[16], k;
    if (ccm_check(nonce_len, aad_len, tag_len))
        return -1;
    ccm_mac(ctx, nonce, nonce_len, aad, aad_len, in, len, tag_len, x);
    ccm_tag_mask(ctx, nonce, nonce_len, s0);
    ccm_ctr(ctx, nonce, nonce_len, in, len, out);
    for (k = 0; k < tag_len; k++)
        tag[k] = (uint8_t)(x[k] ^ s0[k]);
    return 0;
}

int ccm_open(const aes128_ctx_t *ctx, const uint8_t *nonce, uint8_t nonce_len,
             const uint8_t *aad, uint16_t aad_len, const uint8_t *in, uint16_t len,
             uint8_t *out, const uint8_t *tag, uint8_t tag_len)
{
    uint8_t x[16], s0[16], k, diff = 0;
    uint16_t i;
    if (ccm_check(nonce_len, aad_len, tag_len))
        return -1;
    ccm_ctr(ctx, nonce, nonce_len, in, len, out);
    ccm_mac(ctx, nonce, nonce_len, aad, aad_len, out, len, tag_len, x);
    ccm_tag_mask(ctx, nonce, nonce_len, s0);
    for (k = 0; k < tag_len; k++)            /* constant time: no early exit */
        diff |= (uint8_t)(x[k] ^ s0[k] ^ tag[k]);
    if (diff) {
        for (i = 0; i < len; i++)
            out[i] = 0;
        return -1;
    }
    return 0;
}
