/* HKDF-SHA256: PRK = HMAC(salt, IKM); T(i) = HMAC(PRK, T(i-1) | info | i). */
#include "hkdf.h"
#include "sha256.h"

int hkdf_sha256(const uint8_t *salt, uint16_t salt_len, const uint8_t *ikm, uint16_t ikm_len,
                const uint8_t *info, uint16_t info_len, uint8_t *okm, uint16_t okm_len)
{
    static const uint8_t zeros[SHA256_BYTES] = {0};
    hmac_sha256_ctx_t h;
    uint8_t prk[SHA256_BYTES], t[SHA256_BYTES];
    uint16_t done = 0;
    uint8_t counter = 1, k;
    if (okm_len > 255u * SHA256_BYTES)
        return -1;
    if (salt_len == 0) {
        salt = zeros;
        salt_len = SHA256_BYTES;
    }
    hmac_sha256_init(&h, salt, salt_len);
    hmac_sha256_update(&h, ikm, ikm_len);
    hmac_sha256_final(&h, prk);
    while (done < okm_len) {
        hmac_sha256_init(&h, prk, SHA256_BYTES);
        if (counter > 1)
            hmac_sha256_update(&h, t, SHA256_BYTES);
        hmac_sha256_update(&h, info, info_len);
        hmac_sha256_update(&h, &counter, 1);
        hmac_sha256_final(&h, t);
        for (k = 0; k < SHA256_BYTES && done < okm_len; k++)
            okm[done++] = t[k];
        counter++;
    }
    for (k = 0; k < SHA256_BYTES; k++) {     /* leave no key material on the stack */
        prk[k] = 0;
        t[k] = 0;
    }
    return 0;
}
