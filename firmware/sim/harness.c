/* cp_simavr: runs chaos_patrol's firmware images under libsimavr, with the robot around them.
 *
 *   cp_simavr --base base.elf [--dongle dongle.elf] [--link PATH] [--speed X] [--seed N]
 *
 * One AVR (base_usb: the ATmega2560 with its USART0 on the host serial port) or two (dongle
 * ATmega328P with its USART0 on the host port, base ATmega2560, and NRF24L01 models joined
 * by a modelled air). The AVRs run in lock-step by simulated time; the whole simulation is
 * throttled to wall-clock time (--speed 1, the default) because a real serial_bridge_node
 * talks to the pty at 9600 baud: bytes go both ways at the real byte timing (10 bits at
 * 9600 baud each).
 *
 * Around the base: STEP edges (Timer1 OC1A = PB5 right, OC1B = PB6 left) counted per DIR
 * level (PA1 right, PA3 left) and time-stamped, with the EN level (PA4, active low); the
 * 8 Sharp GP2Y0A21 output voltages on ADC0..7 (the Python client turns distances into them with
 * chaos_patrol.ranging.sharp_voltage, the one definition of the curve); an MPU-6050 at 0x68
 * with a set yaw rate.
 *
 * Control: lines on stdin, one answer on stdout for each (see README.md next to this file).
 * Needs libsimavr and libc only.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <sys/resource.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_eeprom.h>
#include <avr_ioport.h>
#include <avr_timer.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_cycle_timers.h>
#include <sim_elf.h>
#include <sim_hex.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_regbit.h>
#include <sim_time.h>

#include "mpu6050.h"
#include "nrf24.h"

#define HOST_BAUD 9600.0
#define HOST_BITS 10.0                 /* 8N1 */
#define EDGE_RING (1u << 20)
#define QBYTES 8192
#define WATCH_LOG 16384
#define DOUBLE_FIRE_CYCLES 64          /* 4 us: no real STEP edge follows another that fast */


typedef struct board {
	const char *name;
	avr_t *avr;
	avr_uart_t *uart0;
	nrf_chip_t *nrf;
} board_t;

typedef struct edge {
	uint64_t t;                         /* cycles */
	uint8_t wheel, dir, en;
} edge_t;

static struct {
	board_t base, dongle;
	board_t *host;                      /* the board whose USART0 is the host serial port */
	int two;
	double speed;
	nrf_air_t air;
	mpu6050_t mpu;
	/* host serial port */
	int pty_master, pty_slave;
	char pty_name[128];
	const char *link_path;
	uint8_t rxq[QBYTES];                /* host -> AVR, waiting for their byte slot */
	uint32_t rxq_r, rxq_w;
	int rx_pumping;
	struct { uint8_t b; uint64_t t; } txq[QBYTES]; /* AVR -> host, written when on the line */
	uint32_t txq_r, txq_w;
	uint64_t tx_line_free;
	uint64_t host_byte_cycles;
	uint64_t bytes_in, bytes_out, bytes_dropped;
	/* steppers */
	avr_irq_t *step_pin[2], *step_comp[2], *dir_pin[2], *en_pin, *led_pin;
	int step_level[2];
	uint64_t comp_last[2];
	int comp_seen[2];
	uint64_t double_fires;
	uint64_t steps[2][2];               /* [wheel][dir] rising edges while enabled */
	uint64_t steps_disabled[2];
	edge_t *edges;
	uint64_t edge_w, edge_r, edge_lost;
	/* time */
	struct timespec wall0;
	uint64_t wall_offset_ns;            /* wall time spent paused */
	double lag_max_ns;
	int paused;
	uint64_t run_until;                 /* cycles, while paused: run to this then pause */
	int running;
	/* RAM watches of the base: sampled every 100 us of simulated time, changes logged */
	struct { uint16_t addr, len; uint8_t last[32]; int used; } watch[4];
	struct { uint64_t t; uint8_t idx, len; uint8_t v[32]; } wlog[WATCH_LOG];
	uint32_t wlog_w, wlog_r, wlog_lost;
	/* control */
	char line[8192];
	size_t line_n;
} H;

/* ---- utilities ------------------------------------------------------------------------- */

static void die(const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	fprintf(stderr, "cp_simavr: ");
	vfprintf(stderr, fmt, ap);
	fprintf(stderr, "\n");
	va_end(ap);
	exit(2);
}

static void logger(avr_t *avr, const int level, const char *fmt, va_list ap)
{
	if (level <= LOG_WARNING) {         /* simavr's default writes traces to stdout */
		fprintf(stderr, "[simavr %s] ", avr ? avr->mmcu : "-");
		vfprintf(stderr, fmt, ap);
	}
}

static uint64_t now_cycles(void)
{
	uint64_t t = H.base.avr->cycle;
	if (H.two && H.dongle.avr->cycle < t)
		t = H.dongle.avr->cycle;
	return t;
}

static double cycles_to_ns(uint64_t c)
{
	return (double)c * 1e9 / (double)H.base.avr->frequency;
}

static uint64_t wall_ns(void)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (uint64_t)(t.tv_sec - H.wall0.tv_sec) * 1000000000ull + (uint64_t)t.tv_nsec -
	       (uint64_t)H.wall0.tv_nsec;
}

static avr_io_t *find_io(avr_t *avr, const char *kind, char name)
{
	for (avr_io_t *io = avr->io_port; io; io = io->next) {
		if (!io->kind || strcmp(io->kind, kind))
			continue;
		if (!strcmp(kind, "uart") && ((avr_uart_t *)io)->name != name)
			continue;
		return io;
	}
	return NULL;
}

static avr_irq_t *pin(avr_t *avr, char port, int bit)
{
	avr_irq_t *irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), bit);
	if (!irq)
		die("%s has no pin P%c%d", avr->mmcu, port, bit);
	return irq;
}

/* ---- loading an image ---------------------------------------------------------------- */

static void sleep_hook(avr_t *avr, avr_cycle_count_t how_long)
{
	(void)avr;
	(void)how_long;                     /* the harness throttles, never simavr */
}

static avr_cycle_count_t bound_sleep(avr_t *avr, avr_cycle_count_t when, void *param)
{
	(void)param;
	/* keeps a sleeping AVR from jumping far ahead of the other one (lock-step skew) */
	return when + avr_usec_to_cycles(avr, 20);
}

/* simavr 1.6 counts a parity bit in every UART frame (11 bits for 8N1, so 8727 baud where
   the firmware set 9600); recompute the frame time from UBRR, U2X, UCSZ, UPM and USBS */
static void uart_timing_hook(avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
	avr_uart_t *p = param;
	avr->data[addr] = v;
	uint32_t ubrr = avr_regbit_get(avr, p->ubrrl) | (avr_regbit_get(avr, p->ubrrh) << 8);
	static const int databits[8] = { 5, 6, 7, 8, 8, 8, 8, 9 };
	int db = databits[avr_regbit_get(avr, p->ucsz) | (avr_regbit_get(avr, p->ucsz2) << 2)];
	int parity = (avr->data[p->ucsz.reg] >> 4) & 3 ? 1 : 0;     /* UPMn1:0 in UCSRnC */
	int bits = 1 + db + parity + 1 + avr_regbit_get(avr, p->usbs);
	uint32_t per_bit = (ubrr + 1) * (avr_regbit_get(avr, p->u2x) ? 8 : 16);
	p->cycles_per_byte = per_bit * (uint32_t)bits;
}

/* avr_reset (a watchdog reset of the firmware, or `reset`) drops every cycle timer:
   re-arm the harness's own (sleep bound, host RX pacing, the radio chip's events) */
static void (*core_reset[2])(avr_t *avr);
static board_t *reset_board[2];

static void host_rx_kick(void);

static void on_reset(avr_t *avr)
{
	for (int i = 0; i < 2; i++) {
		if (!reset_board[i] || reset_board[i]->avr != avr)
			continue;
		if (core_reset[i])
			core_reset[i](avr);
		avr_cycle_timer_register_usec(avr, 20, bound_sleep, NULL);
		if (H.host == reset_board[i]) {
			H.rx_pumping = 0;
			host_rx_kick();
		}
		if (reset_board[i]->nrf)
			nrf_rearm(reset_board[i]->nrf);
	}
}

static void load(board_t *b, const char *name, const char *elf, const char *mcu)
{
	elf_firmware_t f;
	memset(&f, 0, sizeof f);
	if (elf_read_firmware(elf, &f) != 0)
		die("cannot read %s", elf);
	if (!f.mmcu[0])
		snprintf(f.mmcu, sizeof f.mmcu, "%s", mcu);
	if (strcmp(f.mmcu, mcu))
		die("%s is built for %s, the %s board is an %s", elf, f.mmcu, name, mcu);
	if (!f.frequency)
		f.frequency = 16000000;
	if (f.frequency != 16000000)
		die("%s runs at %u Hz; both boards run at 16 MHz", elf, f.frequency);
	b->avr = avr_make_mcu_by_name(f.mmcu);
	if (!b->avr)
		die("simavr does not know the MCU %s", f.mmcu);
	b->name = name;
	avr_init(b->avr);
	avr_load_firmware(b->avr, &f);
	b->avr->sleep = sleep_hook;
	b->avr->vcc = b->avr->avcc = b->avr->aref = 5000;   /* millivolts */
	b->uart0 = (avr_uart_t *)find_io(b->avr, "uart", '0');
	if (!b->uart0)
		die("%s has no USART0", f.mmcu);
	uint32_t flags = 0;                 /* no console echo, no usleep on status polls */
	avr_ioctl(b->avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
	avr_register_io_write(b->avr, b->uart0->ubrrl.reg, uart_timing_hook, b->uart0);
	avr_register_io_write(b->avr, b->uart0->ucsz.reg, uart_timing_hook, b->uart0);
	avr_cycle_timer_register_usec(b->avr, 20, bound_sleep, NULL);
	int slot = reset_board[0] ? 1 : 0;
	reset_board[slot] = b;
	core_reset[slot] = b->avr->reset;
	b->avr->reset = on_reset;
}

/* ---- the host serial port --------------------------------------------------------------- */

static void open_pty(void)
{
	H.pty_master = posix_openpt(O_RDWR | O_NOCTTY);
	if (H.pty_master < 0 || grantpt(H.pty_master) || unlockpt(H.pty_master))
		die("cannot create a pty: %s", strerror(errno));
	snprintf(H.pty_name, sizeof H.pty_name, "%s", ptsname(H.pty_master));
	/* keep the slave open so that the master never sees a hang-up while no client is there,
	   and make it raw before anyone reads it */
	H.pty_slave = open(H.pty_name, O_RDWR | O_NOCTTY);
	if (H.pty_slave < 0)
		die("cannot open %s: %s", H.pty_name, strerror(errno));
	struct termios t;
	tcgetattr(H.pty_slave, &t);
	cfmakeraw(&t);
	cfsetispeed(&t, B9600);
	cfsetospeed(&t, B9600);
	tcsetattr(H.pty_slave, TCSANOW, &t);
	fcntl(H.pty_master, F_SETFL, fcntl(H.pty_master, F_GETFL) | O_NONBLOCK);
	if (H.link_path) {
		unlink(H.link_path);
		if (symlink(H.pty_name, H.link_path))
			die("cannot link %s to %s: %s", H.link_path, H.pty_name, strerror(errno));
	}
}

static avr_cycle_count_t rx_pump(avr_t *avr, avr_cycle_count_t when, void *param)
{
	(void)param;
	if (H.rxq_r == H.rxq_w) {
		H.rx_pumping = 0;
		return 0;
	}
	avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
	              H.rxq[H.rxq_r++ % QBYTES]);
	return when + H.host_byte_cycles;
}

static void host_rx_kick(void)
{
	if (!H.rx_pumping && H.rxq_r != H.rxq_w) {
		H.rx_pumping = 1;
		/* the byte is complete one byte time after its start bit */
		avr_cycle_timer_register(H.host->avr, H.host_byte_cycles, rx_pump, NULL);
	}
}

static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	(void)param;
	avr_t *avr = H.host->avr;
	uint64_t start = avr->cycle > H.tx_line_free ? avr->cycle : H.tx_line_free;
	uint64_t done = start + H.host->uart0->cycles_per_byte;
	H.tx_line_free = done;
	if (H.txq_w - H.txq_r == QBYTES) {
		H.bytes_dropped++;
		return;
	}
	H.txq[H.txq_w % QBYTES].b = (uint8_t)value;
	H.txq[H.txq_w % QBYTES].t = done;
	H.txq_w++;
}

static void host_tx_flush(uint64_t now)
{
	uint8_t buf[256];
	size_t n = 0;
	while (H.txq_r != H.txq_w && H.txq[H.txq_r % QBYTES].t <= now && n < sizeof buf)
		buf[n++] = H.txq[H.txq_r++ % QBYTES].b;
	if (!n)
		return;
	ssize_t w = write(H.pty_master, buf, n);
	if (w < 0)
		w = 0;
	H.bytes_out += (uint64_t)w;
	H.bytes_dropped += n - (size_t)w;   /* nobody reading and the pty buffer full */
}

static void host_read(void)
{
	uint8_t buf[512];
	for (;;) {
		ssize_t n = read(H.pty_master, buf, sizeof buf);
		if (n <= 0)
			break;
		for (ssize_t i = 0; i < n; i++) {
			if (H.rxq_w - H.rxq_r == QBYTES) {
				H.bytes_dropped++;      /* a real USB-serial chip would lose it too */
				continue;
			}
			H.rxq[H.rxq_w++ % QBYTES] = buf[i];
		}
		H.bytes_in += (uint64_t)n;
	}
	host_rx_kick();
}

/* ---- the base's surroundings ------------------------------------------------------------ */

static int pin_level(avr_irq_t *irq)
{
	return irq->value & 1;
}

static void step_edge(int wheel, int level)
{
	if (level == H.step_level[wheel])
		return;
	H.step_level[wheel] = level;
	if (!level)
		return;
	int dir = pin_level(H.dir_pin[wheel]);
	int en = !pin_level(H.en_pin);
	if (en)
		H.steps[wheel][dir]++;
	else
		H.steps_disabled[wheel]++;
	if (H.edge_w - H.edge_r == EDGE_RING) {
		H.edge_r++;
		H.edge_lost++;
	}
	edge_t *e = &H.edges[H.edge_w++ % EDGE_RING];
	e->t = H.base.avr->cycle;
	e->wheel = (uint8_t)wheel;
	e->dir = (uint8_t)dir;
	e->en = (uint8_t)en;
}

/* COM1x bits: the timer drives the pin (simavr does not let the compare output override the
   PORT bit, so the pin IRQ then also carries stale PORT values); else the pin is a GPIO */
static int timer_drives(int wheel)
{
	uint8_t tccr1a = H.base.avr->data[0x80];
	return wheel == 0 ? (tccr1a >> 6) & 3 : (tccr1a >> 4) & 3;
}

static void step_pin_hook(avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	int wheel = (int)(intptr_t)param;
	if (!timer_drives(wheel))
		step_edge(wheel, value & 1);
}

static void step_comp_hook(avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	int wheel = (int)(intptr_t)param;
	int com = timer_drives(wheel);
	if (!com)
		return;
	if (com != 1) {                     /* clear / set on match: the level is the value */
		step_edge(wheel, value & 1);
		return;
	}
	/* toggle on match: each compare event is one toggle. simavr 1.6 sometimes fires one
	   compare event twice a few cycles apart (when the other channel's handler writes its
	   OCR1x at the match); the chip toggles once, so a second event that close is dropped
	   and the harness keeps the chip's level, not simavr's */
	uint64_t now = H.base.avr->cycle;
	if (H.comp_seen[wheel] && now - H.comp_last[wheel] < DOUBLE_FIRE_CYCLES) {
		H.double_fires++;
		return;
	}
	H.comp_seen[wheel] = 1;
	H.comp_last[wheel] = now;
	step_edge(wheel, !H.step_level[wheel]);
}

static void set_voltages(const double *v)
{
	for (int i = 0; i < 8; i++) {
		double u = isfinite(v[i]) ? v[i] : 0.0;
		if (u > 5.0)
			u = 5.0;
		if (u < 0.0)
			u = 0.0;
		avr_raise_irq(avr_io_getirq(H.base.avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + i),
		              (uint32_t)lround(u * 1000.0));
	}
}

static void wire_base(void)
{
	avr_t *avr = H.base.avr;
	H.step_pin[0] = pin(avr, 'B', 5);
	H.step_pin[1] = pin(avr, 'B', 6);
	H.dir_pin[0] = pin(avr, 'A', 1);
	H.dir_pin[1] = pin(avr, 'A', 3);
	H.en_pin = pin(avr, 'A', 4);
	H.led_pin = pin(avr, 'B', 7);
	H.en_pin->value = 1;                /* pulled up: drivers disabled until driven low */
	for (int w = 0; w < 2; w++) {
		avr_irq_register_notify(H.step_pin[w], step_pin_hook, (void *)(intptr_t)w);
		H.step_comp[w] = avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('1'), TIMER_IRQ_OUT_COMP + w);
		if (!H.step_comp[w])
			die("%s has no Timer1 compare output %c", avr->mmcu, 'A' + w);
		avr_irq_register_notify(H.step_comp[w], step_comp_hook, (void *)(intptr_t)w);
	}
	double nothing[8] = { 0 };          /* no reflection: 0 V until the controller sets them */
	set_voltages(nothing);
	mpu6050_attach(&H.mpu, avr, 0x68);
}

/* ---- RAM watches ------------------------------------------------------------------------- */

static void watch_sample(uint64_t now)
{
	for (int i = 0; i < 4; i++) {
		if (!H.watch[i].used)
			continue;
		const uint8_t *v = H.base.avr->data + H.watch[i].addr;
		if (!memcmp(v, H.watch[i].last, H.watch[i].len))
			continue;
		memcpy(H.watch[i].last, v, H.watch[i].len);
		if (H.wlog_w - H.wlog_r == WATCH_LOG) {
			H.wlog_r++;
			H.wlog_lost++;
		}
		uint32_t k = H.wlog_w++ % WATCH_LOG;
		H.wlog[k].t = now;
		H.wlog[k].idx = (uint8_t)i;
		H.wlog[k].len = (uint8_t)H.watch[i].len;
		memcpy(H.wlog[k].v, v, H.watch[i].len);
	}
}

/* ---- EEPROM ------------------------------------------------------------------------------ */

static void eeprom_load(avr_t *avr, const char *path)
{
	size_t len = strlen(path);
	if (len > 4 && !strcmp(path + len - 4, ".hex")) {
		ihex_chunk_p chunks = NULL;
		int n = read_ihex_chunks(path, &chunks);
		if (n < 0)
			die("cannot read the Intel-HEX file %s", path);
		for (int i = 0; i < n; i++) {
			avr_eeprom_desc_t d = { .ee = chunks[i].data, .offset = (uint16_t)chunks[i].baseaddr,
			                        .size = chunks[i].size };
			if (avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d) == -2)
				die("%s does not fit the %s's EEPROM", path, avr->mmcu);
		}
		free_ihex_chunks(chunks);
		return;
	}
	FILE *f = fopen(path, "rb");
	if (!f)
		die("cannot read %s: %s", path, strerror(errno));
	static uint8_t buf[8192];
	size_t n = fread(buf, 1, sizeof buf, f);
	fclose(f);
	avr_eeprom_desc_t d = { .ee = buf, .offset = 0, .size = (uint32_t)n };
	if (n && avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d) == -2)
		die("%s does not fit the %s's EEPROM", path, avr->mmcu);
}

static void eeprom_save(avr_t *avr, const char *path)
{
	avr_eeprom_desc_t d = { .ee = NULL, .offset = 0, .size = avr->e2end + 1 };
	if (avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d) == -2 || !d.ee)
		return;
	FILE *f = fopen(path, "wb");
	if (!f || fwrite(d.ee, 1, d.size, f) != d.size)
		fprintf(stderr, "cp_simavr: cannot write %s\n", path);
	if (f)
		fclose(f);
}

/* ---- control channel ------------------------------------------------------------------- */

static void reply(const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vprintf(fmt, ap);
	va_end(ap);
	fputc('\n', stdout);
	fflush(stdout);
}

static int hexval(int c)
{
	if (c >= '0' && c <= '9') return c - '0';
	if (c >= 'a' && c <= 'f') return c - 'a' + 10;
	if (c >= 'A' && c <= 'F') return c - 'A' + 10;
	return -1;
}

static void print_nrf_stats(const char *who, nrf_chip_t *c)
{
	nrf_stats_t *s = &c->st;
	printf(" %s.tx=%u %s.retx=%u %s.acked=%u %s.max_rt=%u %s.no_ack=%u %s.rx=%u %s.dup=%u"
	       " %s.rx_full=%u %s.deaf=%u %s.mismatch=%u %s.lost=%u %s.collisions=%u %s.spi=%u"
	       " %s.bad_cmd=%u",
	       who, s->tx_packets, who, s->tx_retransmits, who, s->tx_acked, who, s->tx_max_rt,
	       who, s->tx_no_ack, who, s->rx_stored, who, s->rx_duplicates, who, s->rx_fifo_full,
	       who, s->rx_not_listening, who, s->rx_mismatch, who, s->lost_air, who, s->collisions,
	       who, s->spi_bytes, who, s->bad_commands);
}

static void command(char *line)
{
	char *argv[16];
	int argc = 0;
	for (char *tok = strtok(line, " \t\r"); tok && argc < 16; tok = strtok(NULL, " \t\r"))
		argv[argc++] = tok;
	if (!argc)
		return;
	const char *c = argv[0];
	uint64_t now = now_cycles();
	if (!strcmp(c, "time")) {
		reply("ok %.0f", cycles_to_ns(now));
	} else if (!strcmp(c, "adc")) {
		if (argc != 9)
			return reply("err adc wants 8 voltages in volts");
		double v[8];
		for (int i = 0; i < 8; i++)
			v[i] = strtod(argv[i + 1], NULL);
		set_voltages(v);
		reply("ok");
	} else if (!strcmp(c, "yaw")) {
		if (argc != 2)
			return reply("err yaw wants a rate in rad/s");
		mpu6050_set_yaw_rate(&H.mpu, strtod(argv[1], NULL) * 180.0 / M_PI);
		reply("ok %d", mpu6050_gyro_z_raw(&H.mpu));
	} else if (!strcmp(c, "air")) {
		if (argc != 3)
			return reply("err air wants a loss probability and a delay in ms");
		double loss = strtod(argv[1], NULL), delay = strtod(argv[2], NULL);
		if (!(loss >= 0 && loss <= 1) || !(delay >= 0))
			return reply("err air: loss in [0, 1], delay >= 0");
		H.air.loss = loss;
		H.air.delay = (uint64_t)(delay * 1e-3 * (double)H.base.avr->frequency);
		reply("ok");
	} else if (!strcmp(c, "steps")) {
		reply("ok %.0f %llu %llu %llu %llu %llu %llu", cycles_to_ns(now),
		      (unsigned long long)H.steps[0][1], (unsigned long long)H.steps[0][0],
		      (unsigned long long)H.steps[1][1], (unsigned long long)H.steps[1][0],
		      (unsigned long long)H.steps_disabled[0], (unsigned long long)H.steps_disabled[1]);
	} else if (!strcmp(c, "pins")) {
		reply("ok en=%d dir_r=%d dir_l=%d step_r=%d step_l=%d led=%d", !pin_level(H.en_pin),
		      pin_level(H.dir_pin[0]), pin_level(H.dir_pin[1]), H.step_level[0],
		      H.step_level[1], pin_level(H.led_pin));
	} else if (!strcmp(c, "edges")) {
		uint64_t n = H.edge_w - H.edge_r;
		printf("ok %llu %llu\n", (unsigned long long)n, (unsigned long long)H.edge_lost);
		for (; H.edge_r != H.edge_w; H.edge_r++) {
			edge_t *e = &H.edges[H.edge_r % EDGE_RING];
			printf("%.0f %d %d %d\n", cycles_to_ns(e->t), e->wheel, e->dir, e->en);
		}
		H.edge_lost = 0;
		fflush(stdout);
	} else if (!strcmp(c, "airlog")) {
		nrf_air_t *a = &H.air;
		printf("ok %u %u\n", a->log_w - a->log_r, a->log_lost);
		for (; a->log_r != a->log_w; a->log_r++) {
			nrf_air_log_t *l = &a->log[a->log_r % NRF_AIR_LOG];
			const char *from = l->from == 0xFF ? "inject" : a->chip[l->from].name;
			printf("%.0f %s ", cycles_to_ns(l->t), from);
			for (int i = 0; i < l->len; i++)
				printf("%02x", l->data[i]);
			printf("\n");
		}
		a->log_lost = 0;
		fflush(stdout);
	} else if (!strcmp(c, "inject")) {
		if (argc != 3 || !H.two)
			return reply("err inject wants base|dongle and a hex payload (two boards only)");
		int to = !strcmp(argv[1], "base") ? H.base.nrf->index
		       : !strcmp(argv[1], "dongle") ? H.dongle.nrf->index : -1;
		uint8_t d[32];
		size_t len = strlen(argv[2]);
		if (to < 0 || len % 2 || len / 2 > 32)
			return reply("err inject: base|dongle, at most 32 bytes of hex");
		for (size_t i = 0; i < len / 2; i++) {
			int hi = hexval(argv[2][2 * i]), lo = hexval(argv[2][2 * i + 1]);
			if (hi < 0 || lo < 0)
				return reply("err inject: bad hex");
			d[i] = (uint8_t)(hi << 4 | lo);
		}
		nrf_inject(&H.air, to, d, (int)(len / 2));
		reply("ok");
	} else if (!strcmp(c, "stats")) {
		printf("ok t_ns=%.0f lag_max_ns=%.0f host_in=%llu host_out=%llu host_dropped=%llu"
		       " uart_baud=%.1f mpu.reads=%u mpu.writes=%u mpu.nacks=%u step_double_fires=%llu",
		       cycles_to_ns(now), H.lag_max_ns, (unsigned long long)H.bytes_in,
		       (unsigned long long)H.bytes_out, (unsigned long long)H.bytes_dropped,
		       H.host->uart0->cycles_per_byte
		           ? (double)H.host->avr->frequency * HOST_BITS / (double)H.host->uart0->cycles_per_byte
		           : 0.0,
		       H.mpu.reads, H.mpu.writes, H.mpu.nacks, (unsigned long long)H.double_fires);
		if (H.two) {
			print_nrf_stats("base", H.base.nrf);
			print_nrf_stats("dongle", H.dongle.nrf);
		}
		printf("\n");
		fflush(stdout);
	} else if (!strcmp(c, "pause")) {
		H.paused = 1;
		H.run_until = 0;
		reply("ok %.0f", cycles_to_ns(now));
	} else if (!strcmp(c, "resume")) {
		H.paused = 0;
		reply("ok %.0f", cycles_to_ns(now));
	} else if (!strcmp(c, "run")) {
		if (argc != 2 || !H.paused)
			return reply("err run wants a duration in ns, while paused");
		double ns = strtod(argv[1], NULL);
		H.run_until = now + (uint64_t)(ns * 1e-9 * (double)H.base.avr->frequency);
		/* answered when reached */
	} else if (!strcmp(c, "watch")) {
		unsigned addr = argc == 3 ? (unsigned)strtoul(argv[1], NULL, 0) : 0;
		unsigned len = argc == 3 ? (unsigned)strtoul(argv[2], NULL, 0) : 0;
		int i = 0;
		while (i < 4 && H.watch[i].used)
			i++;
		if (!len || len > 32 || addr + len > H.base.avr->ramend + 1u || i == 4)
			return reply("err watch wants a RAM address and 1..32 bytes (4 watches at most)");
		H.watch[i].addr = (uint16_t)addr;
		H.watch[i].len = (uint16_t)len;
		H.watch[i].used = 1;
		memcpy(H.watch[i].last, H.base.avr->data + addr, len);
		reply("ok %d", i);
	} else if (!strcmp(c, "watchlog")) {
		printf("ok %u %u\n", H.wlog_w - H.wlog_r, H.wlog_lost);
		for (; H.wlog_r != H.wlog_w; H.wlog_r++) {
			uint32_t k = H.wlog_r % WATCH_LOG;
			printf("%.0f %d ", cycles_to_ns(H.wlog[k].t), H.wlog[k].idx);
			for (int j = 0; j < H.wlog[k].len; j++)
				printf("%02x", H.wlog[k].v[j]);
			printf("\n");
		}
		H.wlog_lost = 0;
		fflush(stdout);
	} else if (!strcmp(c, "reset")) {
		board_t *b = argc == 2 && !strcmp(argv[1], "base") ? &H.base
		           : argc == 2 && !strcmp(argv[1], "dongle") && H.two ? &H.dongle : NULL;
		if (!b)
			return reply("err reset wants base or dongle");
		avr_reset(b->avr);               /* a reboot: the EEPROM and the radio chip keep state */
		reply("ok %.0f", cycles_to_ns(now));
	} else if (!strcmp(c, "eeprom")) {
		unsigned off = argc > 1 ? (unsigned)strtoul(argv[1], NULL, 0) : 0;
		unsigned len = argc > 2 ? (unsigned)strtoul(argv[2], NULL, 0) : 64;
		avr_eeprom_desc_t d = { .ee = NULL, .offset = (uint16_t)off, .size = len };
		if (len > 4096 || avr_ioctl(H.base.avr, AVR_IOCTL_EEPROM_GET, &d) == -2 || !d.ee)
			return reply("err eeprom: offset and length outside the EEPROM");
		printf("ok ");
		for (unsigned i = 0; i < len; i++)
			printf("%02x", d.ee[i]);
		printf("\n");
		fflush(stdout);
	} else if (!strcmp(c, "quit")) {
		H.running = 0;
		reply("ok");
	} else
		reply("err unknown command %s", c);
}

static void control_read(void)
{
	for (;;) {
		ssize_t n = read(0, H.line + H.line_n, sizeof H.line - 1 - H.line_n);
		if (n == 0) {                   /* the controller went away */
			H.running = 0;
			return;
		}
		if (n < 0)
			return;
		H.line_n += (size_t)n;
		char *start = H.line, *nl;
		while ((nl = memchr(start, '\n', H.line_n - (size_t)(start - H.line)))) {
			*nl = 0;
			command(start);
			start = nl + 1;
		}
		H.line_n -= (size_t)(start - H.line);
		memmove(H.line, start, H.line_n);
		if (H.line_n == sizeof H.line - 1)
			H.line_n = 0;               /* an absurd line: drop it */
	}
}

/* ---- the main loop ----------------------------------------------------------------------- */

static void io_wait(long timeout_ns)
{
	struct pollfd fds[2] = { { .fd = 0, .events = POLLIN }, { .fd = H.pty_master, .events = POLLIN } };
	struct timespec ts = { timeout_ns / 1000000000L, timeout_ns % 1000000000L };
	int r = ppoll(fds, 2, timeout_ns >= 0 ? &ts : NULL, NULL);
	if (r <= 0)
		return;
	if (fds[0].revents & (POLLIN | POLLHUP))
		control_read();
	if (fds[1].revents & POLLIN)
		host_read();
}

static void check_state(board_t *b)
{
	if (b->avr->state == cpu_Crashed || b->avr->state == cpu_Done) {
		fprintf(stderr, "cp_simavr: the %s AVR stopped (%s) at pc 0x%04x, t = %.6f s\n", b->name,
		        b->avr->state == cpu_Crashed ? "crashed" : "sleeping with interrupts off",
		        b->avr->pc, cycles_to_ns(b->avr->cycle) * 1e-9);
		printf("stopped %s\n", b->name);
		fflush(stdout);
		exit(3);
	}
}

static void run(void)
{
	const uint64_t service = avr_usec_to_cycles(H.base.avr, 100);
	const uint64_t io_every = avr_usec_to_cycles(H.base.avr, 1000);
	uint64_t next_service = service, next_io = 0;
	avr_t *a = H.base.avr, *b = H.two ? H.dongle.avr : NULL;
	uint64_t pause_wall = 0;
	while (H.running) {
		if (H.paused && !H.run_until) {
			if (!pause_wall)
				pause_wall = wall_ns();
			io_wait(-1);
			continue;
		}
		if (pause_wall && !H.paused) {
			/* resumed: the wall clock restarts from the simulated time reached (stepped
			   runs while paused go as fast as they can, ahead of or behind the wall) */
			double target = H.speed > 0 ? cycles_to_ns(now_cycles()) / H.speed : 0.0;
			H.wall_offset_ns = wall_ns() - (uint64_t)target;
			pause_wall = 0;
		}
		if (b) {
			while (H.running) {
				avr_t *x = a->cycle <= b->cycle ? a : b;
				if (x->cycle >= next_service)
					break;
				avr_run(x);
				if (x->state > cpu_Running)
					check_state(x == a ? &H.base : &H.dongle);
			}
		} else {
			while (a->cycle < next_service) {
				avr_run(a);
				if (a->state > cpu_Running)
					check_state(&H.base);
			}
		}
		uint64_t now = now_cycles();
		next_service = now + service;
		host_tx_flush(now);
		watch_sample(now);
		if (H.run_until && now >= H.run_until) {
			H.run_until = 0;
			reply("ok %.0f", cycles_to_ns(now));
			continue;
		}
		if (now < next_io)
			continue;
		next_io = now + io_every;
		long wait = 0;
		if (H.speed > 0 && !H.paused) {
			double target = cycles_to_ns(now) / H.speed;
			double wall = (double)(wall_ns() - H.wall_offset_ns);
			if (target > wall)
				wait = (long)(target - wall);
			else if (wall - target > H.lag_max_ns)
				H.lag_max_ns = wall - target;
		}
		io_wait(wait);
	}
}

static void usage(void)
{
	fprintf(stderr,
	        "usage: cp_simavr --base BASE.elf [--dongle DONGLE.elf] [--link PATH] [--speed X]"
	        " [--seed N] [--paused] [--eeprom FILE] [--eeprom-out FILE]\n"
	        "  --base    the base image (ATmega2560); alone, its USART0 is the host serial port\n"
	        "  --dongle  the dongle image (ATmega328P): its USART0 is the host port, NRF24L01\n"
	        "            models join it to the base\n"
	        "  --link    also make PATH a symlink to the pty\n"
	        "  --speed   simulated seconds per wall-clock second (default 1; 0 = unthrottled)\n"
	        "  --seed    seed of the air's loss draws (default 1)\n"
	        "  --paused  start paused (resume / run on the control channel): open the serial\n"
	        "            port first, as a serial client flushes its input when it opens\n"
	        "  --eeprom  the base's EEPROM contents (.hex Intel-HEX, else raw binary)\n"
	        "  --eeprom-out  write the base's EEPROM (raw) there on quit\n");
	exit(2);
}

int main(int argc, char **argv)
{
	const char *base = NULL, *dongle = NULL, *eeprom = NULL, *eeprom_out = NULL;
	uint64_t seed = 1;
	H.speed = 1.0;
	for (int i = 1; i < argc; i++) {
		if (!strcmp(argv[i], "--base") && i + 1 < argc)
			base = argv[++i];
		else if (!strcmp(argv[i], "--dongle") && i + 1 < argc)
			dongle = argv[++i];
		else if (!strcmp(argv[i], "--link") && i + 1 < argc)
			H.link_path = argv[++i];
		else if (!strcmp(argv[i], "--speed") && i + 1 < argc)
			H.speed = strtod(argv[++i], NULL);
		else if (!strcmp(argv[i], "--paused"))
			H.paused = 1;
		else if (!strcmp(argv[i], "--eeprom") && i + 1 < argc)
			eeprom = argv[++i];
		else if (!strcmp(argv[i], "--eeprom-out") && i + 1 < argc)
			eeprom_out = argv[++i];
		else if (!strcmp(argv[i], "--seed") && i + 1 < argc)
			seed = strtoull(argv[++i], NULL, 0);
		else
			usage();
	}
	if (!base || !(H.speed >= 0))
		usage();
	signal(SIGPIPE, SIG_IGN);
	/* a simulated device that must keep the wall clock: ahead of ordinary work where the
	   system allows it (root); otherwise as is */
	if (H.speed > 0)
		setpriority(PRIO_PROCESS, 0, -10);
	avr_global_logger_set(logger);
	H.edges = calloc(EDGE_RING, sizeof(edge_t));
	if (!H.edges)
		die("out of memory");
	nrf_air_init(&H.air, seed);
	load(&H.base, "base", base, "atmega2560");
	if (eeprom)
		eeprom_load(H.base.avr, eeprom);
	wire_base();
	H.host = &H.base;
	if (dongle) {
		H.two = 1;
		load(&H.dongle, "dongle", dongle, "atmega328p");
		H.host = &H.dongle;
		H.base.nrf = nrf_attach(&H.air, H.base.avr, "base", 'B', 0, 'L', 0, 'E', 4);
		H.dongle.nrf = nrf_attach(&H.air, H.dongle.avr, "dongle", 'B', 2, 'B', 1, 'D', 2);
		if (!H.base.nrf || !H.dongle.nrf)
			die("cannot attach the NRF24L01 models");
	}
	H.host_byte_cycles = (uint64_t)llround((double)H.base.avr->frequency * HOST_BITS / HOST_BAUD);
	avr_irq_register_notify(avr_io_getirq(H.host->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
	                        uart_out_hook, NULL);
	open_pty();
	fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
	clock_gettime(CLOCK_MONOTONIC, &H.wall0);
	H.running = 1;
	reply("ready %s", H.pty_name);
	run();
	if (eeprom_out)
		eeprom_save(H.base.avr, eeprom_out);
	if (H.link_path)
		unlink(H.link_path);
	return 0;
}
