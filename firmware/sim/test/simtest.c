/* The harness's own test firmware: exercises every model of cp_simavr through the real AVR
 * peripherals, with the boards' pins of docs/firmware.md. One source for both boards.
 *
 * Serial (USART0, 9600 8N1): one command per line, one answer line for each.
 *   e <text>          echo: "e <text>"
 *   a <ch>            ADC channel ch (AVCC reference): "a <ch> <0..1023>"         (base)
 *   g <fs>            MPU-6050: wake it, GYRO_CONFIG FS_SEL=fs, read WHO_AM_I and
 *                     GYRO_ZOUT: "g <whoami> <gyro_z>"                              (base)
 *   s <top> <dr> <dl> Timer1 CTC, OC1A and OC1B toggling every top+1 cycles at clk/8,
 *                     DIR right/left = dr/dl, EN low (enabled); top 0 stops: "s"     (base)
 *   r <reg>           NRF24L01 register: "r <reg> <value>"
 *   x <hex>           send the bytes as one radio payload to the peer and wait for the
 *                     outcome: "x ok <observe_tx>" or "x max_rt <observe_tx>"
 *   p                 pending radio payloads received: "p <hex> ..." (the peer echoes)
 * The base answers every radio payload it receives with the same bytes plus one, each.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#if defined(__AVR_ATmega2560__)
#define BASE 1
#define CSN_PORT PORTB
#define CSN_BIT 0
#define CE_PORT PORTL
#define CE_DDR DDRL
#define CE_BIT 0
#define SPI_DDR DDRB
#define SPI_DDR_BITS ((1 << 0) | (1 << 1) | (1 << 2))   /* SS/CSN, SCK, MOSI */
#else
#define BASE 0
#define CSN_PORT PORTB
#define CSN_BIT 2
#define CE_PORT PORTB
#define CE_DDR DDRB
#define CE_BIT 1
#define SPI_DDR DDRB
#define SPI_DDR_BITS ((1 << 2) | (1 << 3) | (1 << 5))   /* SS/CSN, MOSI, SCK */
#endif

/* ---- serial ------------------------------------------------------------------------ */

static void uart_init(void)
{
	UBRR0 = 103;                                       /* 9600 baud at 16 MHz */
	UCSR0B = (1 << RXEN0) | (1 << TXEN0);
	UCSR0C = (1 << UCSZ01) | (1 << UCSZ00);
}

static void put(char c)
{
	while (!(UCSR0A & (1 << UDRE0)))
		;
	UDR0 = (uint8_t)c;
}

static void puts_(const char *s)
{
	while (*s)
		put(*s++);
}

static void putu(uint16_t v)
{
	char b[6];
	utoa(v, b, 10);
	puts_(b);
}

#if BASE
static void puti(int16_t v)
{
	char b[7];
	itoa(v, b, 10);
	puts_(b);
}
#endif

static void puthex(uint8_t v)
{
	static const char h[] = "0123456789abcdef";
	put(h[v >> 4]);
	put(h[v & 15]);
}

/* ---- SPI and the NRF24L01 ------------------------------------------------------------ */

static uint8_t spi(uint8_t b)
{
	SPDR = b;
	while (!(SPSR & (1 << SPIF)))
		;
	return SPDR;
}

static void csn(uint8_t high)
{
	if (high)
		CSN_PORT |= 1 << CSN_BIT;
	else
		CSN_PORT &= ~(1 << CSN_BIT);
}

static void ce(uint8_t high)
{
	if (high)
		CE_PORT |= 1 << CE_BIT;
	else
		CE_PORT &= ~(1 << CE_BIT);
}

static uint8_t nrf_read(uint8_t reg)
{
	csn(0);
	spi(reg & 0x1F);
	uint8_t v = spi(0xFF);
	csn(1);
	return v;
}

static void nrf_write(uint8_t reg, uint8_t v)
{
	csn(0);
	spi(0x20 | (reg & 0x1F));
	spi(v);
	csn(1);
}

static void nrf_write_addr(uint8_t reg, const uint8_t *a)
{
	csn(0);
	spi(0x20 | reg);
	for (uint8_t i = 0; i < 5; i++)
		spi(a[i]);
	csn(1);
}

static uint8_t nrf_cmd(uint8_t c)
{
	csn(0);
	uint8_t s = spi(c);
	csn(1);
	return s;
}

static void delay_us(uint16_t n)
{
	while (n--)
		__builtin_avr_delay_cycles(16);
}

static const uint8_t ADDR_BASE[5] = { 'c', 'p', 'B', 'A', 'S' };
static const uint8_t ADDR_DONGLE[5] = { 'c', 'p', 'D', 'O', 'N' };

static void nrf_init(void)
{
	SPI_DDR |= SPI_DDR_BITS;
	CE_DDR |= 1 << CE_BIT;
	csn(1);
	ce(0);
	SPCR = (1 << SPE) | (1 << MSTR);                    /* clk/4 = 4 MHz */
	const uint8_t *mine = BASE ? ADDR_BASE : ADDR_DONGLE;
	const uint8_t *peer = BASE ? ADDR_DONGLE : ADDR_BASE;
	nrf_write(0x05, 76);                                /* RF_CH */
	nrf_write(0x06, 0x06);                              /* RF_SETUP: 1 Mbps, 0 dBm */
	nrf_write(0x03, 0x03);                              /* SETUP_AW: 5 bytes */
	nrf_write(0x04, 0x15);                              /* SETUP_RETR: ARD 500 us, ARC 5 */
	nrf_write(0x01, 0x03);                              /* EN_AA pipes 0, 1 */
	nrf_write(0x02, 0x03);                              /* EN_RXADDR pipes 0, 1 */
	nrf_write(0x1D, 0x04);                              /* FEATURE: EN_DPL */
	nrf_write(0x1C, 0x03);                              /* DYNPD pipes 0, 1 */
	nrf_write_addr(0x0A, peer);                         /* RX_ADDR_P0 = TX_ADDR for the acks */
	nrf_write_addr(0x10, peer);                         /* TX_ADDR */
	nrf_write_addr(0x0B, mine);                         /* RX_ADDR_P1: what we listen on */
	nrf_cmd(0xE1);
	nrf_cmd(0xE2);
	nrf_write(0x07, 0x70);
	nrf_write(0x00, 0x0F);                              /* CRC 2 B, PWR_UP, PRIM_RX */
	delay_us(2000);
	ce(1);
}

static volatile uint8_t irq_count;

#if BASE
ISR(INT4_vect) { irq_count++; }
#else
ISR(INT0_vect) { irq_count++; }
#endif

/* send one payload; 1 = acked, 0 = MAX_RT */
static uint8_t nrf_send(const uint8_t *d, uint8_t n)
{
	ce(0);
	nrf_write(0x00, 0x0E);                              /* PRIM_RX = 0 */
	csn(0);
	spi(0xA0);
	for (uint8_t i = 0; i < n; i++)
		spi(d[i]);
	csn(1);
	ce(1);
	delay_us(15);
	ce(0);
	uint8_t s;
	for (;;) {
		s = nrf_cmd(0xFF);
		if (s & 0x30)
			break;
	}
	if (s & 0x10)
		nrf_cmd(0xE1);                                  /* FLUSH_TX after MAX_RT */
	nrf_write(0x07, 0x30);
	nrf_write(0x00, 0x0F);
	ce(1);
	return (s & 0x20) ? 1 : 0;
}

static uint8_t nrf_recv(uint8_t *d)
{
	if (nrf_read(0x17) & 0x01)                          /* FIFO_STATUS RX_EMPTY */
		return 0;
	csn(0);
	spi(0x60);
	uint8_t n = spi(0xFF);
	csn(1);
	if (n > 32) {
		nrf_cmd(0xE2);
		return 0;
	}
	csn(0);
	spi(0x61);
	for (uint8_t i = 0; i < n; i++)
		d[i] = spi(0xFF);
	csn(1);
	nrf_write(0x07, 0x40);
	return n;
}

/* ---- base peripherals -------------------------------------------------------------------- */

#if BASE
static uint16_t adc(uint8_t ch)
{
	ADMUX = (1 << REFS0) | (ch & 7);                    /* AVCC */
	ADCSRB = 0;
	ADCSRA = (1 << ADEN) | (1 << ADSC) | 7;             /* clk/128 */
	while (ADCSRA & (1 << ADSC))
		;
	return ADC;
}

static uint8_t twi_wait(void)
{
	while (!(TWCR & (1 << TWINT)))
		;
	return TWSR & 0xF8;
}

static uint8_t twi_start(uint8_t sla)
{
	TWCR = (1 << TWINT) | (1 << TWSTA) | (1 << TWEN);
	twi_wait();
	TWDR = sla;
	TWCR = (1 << TWINT) | (1 << TWEN);
	return twi_wait();
}

static void twi_stop(void)
{
	TWCR = (1 << TWINT) | (1 << TWSTO) | (1 << TWEN);
}

static uint8_t twi_write(uint8_t b)
{
	TWDR = b;
	TWCR = (1 << TWINT) | (1 << TWEN);
	return twi_wait();
}

static uint8_t twi_read(uint8_t ack)
{
	TWCR = (1 << TWINT) | (1 << TWEN) | (ack ? (1 << TWEA) : 0);
	twi_wait();
	return TWDR;
}

static void mpu_write(uint8_t reg, uint8_t v)
{
	twi_start(0x68 << 1);
	twi_write(reg);
	twi_write(v);
	twi_stop();
}

static void mpu_read(uint8_t reg, uint8_t *d, uint8_t n)
{
	twi_start(0x68 << 1);
	twi_write(reg);
	twi_start((0x68 << 1) | 1);
	for (uint8_t i = 0; i < n; i++)
		d[i] = twi_read(i + 1 < n);
	twi_stop();
}
#endif

/* ---- commands ------------------------------------------------------------------------ */

static char line[80];
static uint8_t line_n;
static uint8_t pend[3][32], pend_n[3], npend;

static const char *skip(const char *s)
{
	while (*s == ' ')
		s++;
	return s;
}

static uint16_t num(const char **s)
{
	*s = skip(*s);
	return (uint16_t)strtoul(*s, (char **)s, 0);
}

static uint8_t hexnib(char c)
{
	return c <= '9' ? c - '0' : (c | 0x20) - 'a' + 10;
}

static void do_line(void)
{
	const char *s = line + 1;
	switch (line[0]) {
	case 'e':
		puts_(line);
		break;
#if BASE
	case 'a': {
		uint8_t ch = (uint8_t)num(&s);
		puts_("a ");
		putu(ch);
		put(' ');
		putu(adc(ch));
		break;
	}
	case 'g': {
		uint8_t fs = (uint8_t)num(&s);
		uint8_t who, z[2];
		mpu_write(0x6B, 0x01);                          /* wake, PLL on gyro X */
		mpu_write(0x1B, (uint8_t)(fs << 3));
		mpu_read(0x75, &who, 1);
		mpu_read(0x47, z, 2);
		puts_("g ");
		putu(who);
		put(' ');
		puti((int16_t)((z[0] << 8) | z[1]));
		break;
	}
	case 's': {
		uint16_t top = num(&s);
		uint8_t dr = (uint8_t)num(&s), dl = (uint8_t)num(&s);
		DDRA |= (1 << 1) | (1 << 3) | (1 << 4);
		DDRB |= (1 << 5) | (1 << 6);
		PORTA = (PORTA & ~((1 << 1) | (1 << 3))) | (dr ? 1 << 1 : 0) | (dl ? 1 << 3 : 0);
		if (top) {
			PORTA &= ~(1 << 4);                         /* EN low: enabled */
			TCCR1A = (1 << COM1A0) | (1 << COM1B0);     /* toggle OC1A, OC1B */
			OCR1A = top;
			OCR1B = top;
			TCNT1 = 0;
			TCCR1B = (1 << WGM12) | (1 << CS11);        /* CTC, clk/8 */
		} else {
			TCCR1B = 0;
			TCCR1A = 0;
			PORTA |= 1 << 4;
		}
		puts_("s");
		break;
	}
#endif
	case 'r': {
		uint8_t reg = (uint8_t)num(&s);
		puts_("r ");
		putu(reg);
		put(' ');
		putu(nrf_read(reg));
		break;
	}
	case 'x': {
		uint8_t d[32], n = 0;
		s = skip(s);
		while (s[0] && s[1] && n < 32) {
			d[n++] = (uint8_t)(hexnib(s[0]) << 4 | hexnib(s[1]));
			s += 2;
		}
		uint8_t ok = nrf_send(d, n);
		puts_(ok ? "x ok " : "x max_rt ");
		putu(nrf_read(0x08));
		break;
	}
	case 'p':
		put('p');
		for (uint8_t i = 0; i < npend; i++) {
			put(' ');
			for (uint8_t j = 0; j < pend_n[i]; j++)
				puthex(pend[i][j]);
		}
		npend = 0;
		puts_(" irq=");
		putu(irq_count);
		break;
	default:
		puts_("?");
	}
	put('\n');
}

int main(void)
{
	uart_init();
	nrf_init();
#if BASE
	EICRB = (1 << ISC41);                               /* INT4 on the falling edge */
	EIMSK = 1 << INT4;
	TWBR = 12;                                          /* 400 kHz */
	DDRB |= 1 << 7;
	PORTB |= 1 << 7;                                    /* LED on */
#else
	EICRA = (1 << ISC01);
	EIMSK = 1 << INT0;
#endif
	sei();
	puts_("hello\n");
	for (;;) {
		uint8_t d[32], n = nrf_recv(d);
		if (n) {
#if BASE
			for (uint8_t i = 0; i < n; i++)
				d[i]++;
			nrf_send(d, n);
#else
			if (npend < 3) {
				memcpy(pend[npend], d, n);
				pend_n[npend++] = n;
			}
#endif
		}
		if (UCSR0A & (1 << RXC0)) {
			char c = (char)UDR0;
			if (c == '\n') {
				line[line_n] = 0;
				do_line();
				line_n = 0;
			} else if (line_n < sizeof line - 1)
				line[line_n++] = c;
		}
	}
}
