/* Frame assembly; see frame.h. */
#include "frame.h"

void frame_asm_init(frame_asm_t *f)
{
    f->len = 0;
    f->skip = 0;
    f->stats.frames = f->stats.overlong = f->stats.holes = 0;
}

uint8_t frame_asm_feed(frame_asm_t *f, int16_t c)
{
    if (c == FRAME_LOST) {
        if (!f->skip)
            f->stats.holes++;
        f->skip = 1;
        f->len = 0;
        return 0;
    }
    if (f->skip) {
        if (c == 0)
            f->skip = 0;
        return 0;
    }
    if (f->len && f->buf[f->len - 1] == 0)
        f->len = 0;                 /* the previous call delivered a frame */
    if (c == 0 && f->len == 0)
        return 0;                   /* a lone delimiter */
    if (f->len == FRAME_MAX - 1 && c != 0) {
        f->stats.overlong++;
        f->skip = 1;
        f->len = 0;
        return 0;
    }
    f->buf[f->len++] = (uint8_t)c;
    if (c != 0)
        return 0;
    f->stats.frames++;
    return f->len;
}
