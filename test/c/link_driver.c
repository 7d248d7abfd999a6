/* Test driver of firmware/core for test/test_link_c.py: reads one command per line from
 * stdin, answers on stdout, so pytest can compare the C with the Python byte for byte.
 *
 *   aes KEY PT | ccm_seal KEY NONCE AAD PT M | ccm_open KEY NONCE AAD CT M | sha256 MSG
 *   hmac KEY MSG | hkdf IKM SALT INFO L | cobs_enc DATA | cobs_dec BLOCK | keycheck KEY
 *   init KEY BOOT SPR MICRO R10UM HT10UM GYRO MAXRATE MAXACC FWMAJ FWMIN  (KEY '-': none)
 *   entropy V | rx DATA NOW | poll NOW | due NOW | fault CODE DETAIL
 *   tel NOW STEPS_R STEPS_L GYRO BITS IR0 .. IR7 | state
 *
 * Byte strings are hex ('-' for empty). Every answer is its result line (if any), then one
 * 'tx HEX' line per frame the endpoint queued, then a line '.'. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "aes128.h"
#include "ccm.h"
#include "cobs.h"
#include "hkdf.h"
#include "link.h"
#include "sha256.h"

static uint8_t buf[6][512];

static int unhex(const char *s, uint8_t *out)
{
    int n = 0;
    if (strcmp(s, "-") == 0)
        return 0;
    while (s[0] && s[1]) {
        unsigned v;
        sscanf(s, "%2x", &v);
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void puthex(const uint8_t *p, int n)
{
    int i;
    if (n == 0)
        printf("-");
    for (i = 0; i < n; i++)
        printf("%02x", p[i]);
    printf("\n");
}

static link_t link;

static void drain(void)
{
    uint8_t frame[LINK_MAX_WIRE];
    uint8_t n;
    while ((n = link_tx_pop(&link, frame)) != 0) {
        printf("tx ");
        puthex(frame, n);
    }
    printf(".\n");
    fflush(stdout);
}

int main(void)
{
    char line[2048];
    char *tok[24];
    while (fgets(line, sizeof line, stdin)) {
        int nt = 0;
        char *p = strtok(line, " \t\r\n");
        while (p && nt < 24) {
            tok[nt++] = p;
            p = strtok(0, " \t\r\n");
        }
        if (nt == 0)
            continue;
        if (strcmp(tok[0], "aes") == 0) {
            aes128_ctx_t c;
            unhex(tok[1], buf[0]);
            unhex(tok[2], buf[1]);
            aes128_init(&c, buf[0]);
            aes128_encrypt(&c, buf[1], buf[2]);
            puthex(buf[2], 16);
        } else if (strcmp(tok[0], "ccm_seal") == 0 || strcmp(tok[0], "ccm_open") == 0) {
            aes128_ctx_t c;
            int nn, na, np, m = atoi(tok[5]);
            unhex(tok[1], buf[0]);
            nn = unhex(tok[2], buf[1]);
            na = unhex(tok[3], buf[2]);
            np = unhex(tok[4], buf[3]);
            aes128_init(&c, buf[0]);
            if (tok[0][4] == 's') {
                ccm_seal(&c, buf[1], (uint8_t)nn, buf[2], (uint16_t)na, buf[3], (uint16_t)np,
                         buf[4], buf[4] + np, (uint8_t)m);
                puthex(buf[4], np + m);
            } else if (ccm_open(&c, buf[1], (uint8_t)nn, buf[2], (uint16_t)na, buf[3],
                                (uint16_t)(np - m), buf[4], buf[3] + np - m, (uint8_t)m)) {
                printf("FAIL\n");
            } else {
                puthex(buf[4], np - m);
            }
        } else if (strcmp(tok[0], "sha256") == 0) {
            sha256_ctx_t c;
            int n = unhex(tok[1], buf[0]);
            sha256_init(&c);
            sha256_update(&c, buf[0], (uint16_t)n);
            sha256_final(&c, buf[1]);
            puthex(buf[1], 32);
        } else if (strcmp(tok[0], "hmac") == 0) {
            hmac_sha256_ctx_t c;
            int nk = unhex(tok[1], buf[0]), nm = unhex(tok[2], buf[1]);
            hmac_sha256_init(&c, buf[0], (uint16_t)nk);
            hmac_sha256_update(&c, buf[1], (uint16_t)nm);
            hmac_sha256_final(&c, buf[2]);
            puthex(buf[2], 32);
        } else if (strcmp(tok[0], "hkdf") == 0) {
            int ni = unhex(tok[1], buf[0]), ns = unhex(tok[2], buf[1]);
            int nf = unhex(tok[3], buf[2]), L = atoi(tok[4]);
            hkdf_sha256(buf[1], (uint16_t)ns, buf[0], (uint16_t)ni, buf[2], (uint16_t)nf,
                        buf[3], (uint16_t)L);
            puthex(buf[3], L);
        } else if (strcmp(tok[0], "cobs_enc") == 0) {
            int n = unhex(tok[1], buf[0]);
            puthex(buf[1], cobs_encode(buf[0], (uint8_t)n, buf[1]));
        } else if (strcmp(tok[0], "cobs_dec") == 0) {
            int n = unhex(tok[1], buf[0]);
            int16_t r = cobs_decode(buf[0], (uint8_t)n, buf[1]);
            if (r < 0)
                printf("FAIL\n");
            else
                puthex(buf[1], r);
        } else if (strcmp(tok[0], "keycheck") == 0) {
            unhex(tok[1], buf[0]);
            link_key_check(buf[0], buf[1]);
            puthex(buf[1], 4);
        } else if (strcmp(tok[0], "init") == 0) {
            link_robot_t r;
            int has = unhex(tok[1], buf[0]) == 32;
            r.steps_per_rev = (uint16_t)atoi(tok[3]);
            r.microsteps = (uint8_t)atoi(tok[4]);
            r.wheel_radius_10um = (uint16_t)atoi(tok[5]);
            r.half_track_10um = (uint16_t)atoi(tok[6]);
            r.gyro_lsb_urads = (uint16_t)atoi(tok[7]);
            r.max_step_rate = (uint16_t)atoi(tok[8]);
            r.max_step_accel_10 = (uint16_t)atoi(tok[9]);
            r.fw_major = (uint8_t)atoi(tok[10]);
            r.fw_minor = (uint8_t)atoi(tok[11]);
            link_init(&link, has ? buf[0] : 0, (uint32_t)strtoul(tok[2], 0, 10), &r);
        } else if (strcmp(tok[0], "entropy") == 0) {
            link_add_entropy(&link, (uint16_t)strtoul(tok[1], 0, 10));
        } else if (strcmp(tok[0], "rx") == 0) {
            int n = unhex(tok[1], buf[0]);
            link_rx(&link, buf[0], (uint16_t)n, (uint32_t)strtoul(tok[2], 0, 10));
        } else if (strcmp(tok[0], "poll") == 0) {
            link_poll(&link, (uint32_t)strtoul(tok[1], 0, 10));
        } else if (strcmp(tok[0], "due") == 0) {
            printf("%d\n", link_telemetry_due(&link, (uint32_t)strtoul(tok[1], 0, 10)));
        } else if (strcmp(tok[0], "fault") == 0) {
            link_raise_fault(&link, (uint8_t)atoi(tok[1]), (int16_t)atoi(tok[2]));
        } else if (strcmp(tok[0], "tel") == 0) {
            uint16_t ir[8];
            int i;
            for (i = 0; i < 8; i++)
                ir[i] = (uint16_t)atoi(tok[6 + i]);
            link_send_telemetry(&link, (uint32_t)strtoul(tok[1], 0, 10),
                                (int32_t)strtol(tok[2], 0, 10), (int32_t)strtol(tok[3], 0, 10),
                                (int16_t)atoi(tok[4]), (uint8_t)atoi(tok[5]), ir);
        } else if (strcmp(tok[0], "state") == 0) {
            const link_counters_t *c = &link.counters;
            printf("%d %ld %ld %d %d %u %u %u %u %u %u %u %u %u %u\n", link.enabled,
                   (long)link.rate_r_msps, (long)link.rate_l_msps, link.refused,
                   link.watchdog_tripped, link.faults_active, c->rx_ok, c->rx_auth,
                   c->rx_replay, c->cmd_late, c->cmd_bad, c->hellos, c->sessions,
                   c->malformed, link_status(&link, 0));
        } else {
            printf("ERR unknown command %s\n", tok[0]);
        }
        drain();
    }
    return 0;
}
