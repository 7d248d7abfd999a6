/* COBS (Cheshire and Baker, 1999), the framing of the link: a 0x00 always ends a frame. */
#include "cobs.h"

uint8_t cobs_encode(const uint8_t *in, uint8_t n, uint8_t *out)
{
    uint8_t code_i = 0, o = 1, code = 1, i;
    for (i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_i] = code;
            code_i = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            code++;
        }
    }
    out[code_i] = code;
    return o;
}

int16_t cobs_decode(const uint8_t *in, uint8_t n, uint8_t *out)
{
    uint8_t i = 0, o = 0;
    if (n == 0)
        return -1;
    while (i < n) {
        uint8_t code = in[i++], k;
        if (code == 0 || (uint16_t)i + code - 1 > n)
            return -1;
        for (k = 1; k < code; k++) {
            if (in[i] == 0)
                return -1;
            out[o++] = in[i++];
        }
        if (code != 0xFF && i < n)
            out[o++] = 0;
    }
    return o;
}
