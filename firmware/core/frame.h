/* Frame assembly from a byte stream: the bytes up to and including a 0x00 delimiter.
 *
 * Used by the dongle (USB-serial -> radio: one frame = one payload) and by the radio base
 * (payload bytes -> the link endpoint). A frame is at most FRAME_MAX bytes with its 0x00,
 * the size of one NRF24L01 payload. The assembler
 *   - ignores lone 0x00 (a sender flushes the receiver with them),
 *   - drops a frame that grows past FRAME_MAX without a 0x00, and everything up to the next
 *     0x00 (overlong),
 *   - drops a frame in which the UART lost a byte (framing error, overrun, full ring), up
 *     to the next 0x00, so that a frame with a hole never goes on the air.
 * It looks at nothing else: the dongle relays, it does not judge frames.
 */
#ifndef CP_FRAME_H
#define CP_FRAME_H

#include <stdint.h>

#define FRAME_MAX 32u
#define FRAME_LOST (-2)     /* feed() input: a byte was lost at this place */

typedef struct {
    uint16_t frames;        /* complete frames delivered */
    uint16_t overlong;      /* frames dropped for exceeding FRAME_MAX */
    uint16_t holes;         /* frames dropped because a byte was lost */
} frame_stats_t;

typedef struct {
    uint8_t buf[FRAME_MAX];
    uint8_t len;
    uint8_t skip;           /* dropping until the next 0x00 */
    frame_stats_t stats;
} frame_asm_t;

void frame_asm_init(frame_asm_t *f);

/* Feed one byte (0..255) or FRAME_LOST; returns the length of the frame completed by it
 * (in f->buf, delimiter included), or 0. The frame stays in f->buf until the next feed. */
uint8_t frame_asm_feed(frame_asm_t *f, int16_t c);

#endif
