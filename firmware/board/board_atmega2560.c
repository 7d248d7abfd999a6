/* Board layer of the robot (ATmega2560, Arduino Mega 2560): pins, the two step generators
 * on Timer1's output-compare units, the ADC of the Sharp sensors, the TWI of the gyro.
 * The shared parts (UART, clocks, SPI, EEPROM) are board_avr.c. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>
#include <util/twi.h>

#include "board.h"
#include "board_pins.h"

#define TWI_TIMEOUT 4000u            /* polls of TWINT: > 1 ms, a byte takes 23 us */
#define TWI_ERR_TIMEOUT 0xFFu
#define TWI_ERR_BUS 0xFEu

static stepgen_t gen[2];             /* 0 right (OC1A), 1 left (OC1B) */

void board_init(void)
{
    /* Drivers disabled before anything else: EN (active low) high. The drivers need a
     * pull-up on EN as well, so that they stay off while the MCU is in reset. */
    MOTOR_PORT |= _BV(EN_BIT);
    MOTOR_DDR |= _BV(EN_BIT) | _BV(DIR_R_BIT) | _BV(DIR_L_BIT);
    MOTOR_PORT |= _BV(DIR_R_BIT) | _BV(DIR_L_BIT);      /* forward */
    STEP_DDR |= _BV(STEP_R_BIT) | _BV(STEP_L_BIT) | _BV(LED_BIT);
    /* The JTAG port takes PF4..PF7 = ADC4..7 (four Sharp sensors) unless disabled: JTD must
     * be written twice within four cycles, whatever the JTAGEN fuse says. */
    MCUCR = _BV(JTD);
    MCUCR = _BV(JTD);
    /* SPI: SCK, MOSI, CSN (= SS) outputs, CSN high; MISO input. CE output low. */
    NRF_CSN_PORT |= _BV(NRF_CSN_BIT);
    SPI_DDR |= _BV(SPI_SCK_BIT) | _BV(SPI_MOSI_BIT) | _BV(SPI_SS_BIT);
    NRF_CE_DDR |= _BV(NRF_CE_BIT);
    NRF_IRQ_PORT |= _BV(NRF_IRQ_BIT);
    /* ADC: AVCC reference, 16 MHz / 128 = 125 kHz, digital inputs of PF0..7 off */
    ADMUX = _BV(REFS0);
    ADCSRB = 0;
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    DIDR0 = 0xFF;
    /* TWI: 400 kHz = 16 MHz / (16 + 2 * 12); SDA / SCL pull-ups on (the module has its own) */
    PORTD |= _BV(PD0) | _BV(PD1);
    TWSR = 0;
    TWBR = 12;
    TWCR = _BV(TWEN);
    board_avr_init();                                   /* Timer1 runs from here on */
    stepgen_init(&gen[0]);
    stepgen_init(&gen[1]);
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        uint16_t now = TCNT1;
        /* both compare units disconnected: the STEP pins are low through PORTB */
        TCCR1A = 0;
        OCR1A = (uint16_t)(now + stepgen_start(&gen[0]));
        OCR1B = (uint16_t)(now + stepgen_start(&gen[1]) + STEP_CHUNK / 2u);
        TIFR1 = _BV(OCF1A) | _BV(OCF1B);
        TIMSK1 = _BV(OCIE1A) | _BV(OCIE1B);
    }
}

/* ---- steppers ----------------------------------------------------------------------- */

/* The compare units run in toggle mode while edges are scheduled: a match toggles the STEP
 * pin in hardware at its compare value. For a wait (a match that must not make an edge: a
 * half period longer than STEP_CHUNK, or standstill) the unit is disconnected (COM1x = 00)
 * and the pin holds its level through its PORT bit, set to that level first, so neither
 * switch makes a glitch; the unit's own output latch keeps the same level meanwhile, since
 * a disconnected unit does not act on matches. At rates above 250 steps/s there is no wait
 * and TCCR1A is never written. (Toggle mode is also what simavr 1.6 models faithfully; its
 * set/clear-on-match modes raise the output at the wrong times.) */
#define STEP_ISR(gen_, ocr_, com0_, step_bit_, dir_bit_)                                   \
    do {                                                                                   \
        stepgen_match(&(gen_));                                                            \
        (ocr_) += (gen_).delta;                                                            \
        if ((gen_).edge) {                                                                 \
            TCCR1A |= _BV(com0_);                       /* toggle on match */              \
        } else if (TCCR1A & _BV(com0_)) {                                                  \
            if ((gen_).level)                                                              \
                PORTB |= _BV(step_bit_);                                                   \
            else                                                                           \
                PORTB &= (uint8_t)~_BV(step_bit_);                                         \
            TCCR1A &= (uint8_t)~_BV(com0_);             /* disconnected: PORT holds */     \
        }                                                                                  \
        if ((gen_).dir)                                                                    \
            MOTOR_PORT |= _BV(dir_bit_);                                                   \
        else                                                                               \
            MOTOR_PORT &= (uint8_t)~_BV(dir_bit_);                                         \
    } while (0)

ISR(TIMER1_COMPA_vect)
{
    STEP_ISR(gen[0], OCR1A, COM1A0, STEP_R_BIT, DIR_R_BIT);
}

ISR(TIMER1_COMPB_vect)
{
    STEP_ISR(gen[1], OCR1B, COM1B0, STEP_L_BIT, DIR_L_BIT);
}

void board_motor_cutoff(void)       /* in the ms ISR: the other ISRs cannot run */
{
    MOTOR_PORT |= _BV(EN_BIT);
    gen[0].next.half = 0;
    gen[0].next.dir = gen[0].cur.dir;
    gen[0].next_new = 1;
    gen[1].next.half = 0;
    gen[1].next.dir = gen[1].cur.dir;
    gen[1].next_new = 1;
}

void board_steppers_enable(uint8_t on)
{
    if (on)
        MOTOR_PORT &= (uint8_t)~_BV(EN_BIT);
    else
        MOTOR_PORT |= _BV(EN_BIT);
}

void board_step_order(uint8_t wheel, const step_order_t *o)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        gen[wheel].next = *o;
        gen[wheel].next_new = 1;
    }
}

uint8_t board_steps_idle(void)
{
    uint8_t idle;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        idle = !gen[0].next_new && !gen[0].cur.half && !gen[0].level
               && !gen[1].next_new && !gen[1].cur.half && !gen[1].level;
    }
    return idle;
}

int32_t board_step_count(uint8_t wheel)
{
    int32_t n;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { n = gen[wheel].steps; }
    return n;
}

void board_led(uint8_t on)
{
    if (on)
        PORTB |= _BV(LED_BIT);
    else
        PORTB &= (uint8_t)~_BV(LED_BIT);
}

/* ---- ADC ---------------------------------------------------------------------------- */

void board_adc_start(uint8_t channel)
{
    ADMUX = (uint8_t)(_BV(REFS0) | (channel & 0x1F));  /* 0..7, or 0x1E: the 1.1 V bandgap */
    ADCSRA |= _BV(ADSC);
}

int16_t board_adc_result(void)
{
    if (ADCSRA & _BV(ADSC))
        return -1;
    return (int16_t)ADC;
}

/* ---- TWI (polled; a 2-byte register read takes ~140 us at 400 kHz) ------------------ */

static uint8_t twi_go(uint8_t cr)
{
    uint16_t n = TWI_TIMEOUT;
    TWCR = (uint8_t)(cr | _BV(TWINT) | _BV(TWEN));
    while (!(TWCR & _BV(TWINT)))
        if (!--n)
            return 0;
    return 1;
}

static void twi_abort(uint8_t e)
{
    TWCR = (uint8_t)(_BV(TWINT) | _BV(TWEN) | _BV(TWSTO));
    if (e == TWI_ERR_TIMEOUT || e == TWI_ERR_BUS) {     /* a stuck bus: restart the unit */
        TWCR = 0;
        TWCR = _BV(TWEN);
    }
}

/* One TWI step. Failure is a status that says so (no acknowledge, arbitration lost, bus
 * error) or a timeout; any other status is the step's expected progress. Checking for the
 * exact expected status instead would add nothing on hardware and fails under simavr 1.6,
 * whose TWI reports some steps with the wrong code (0x28 after an acknowledged SLA+W). */
static uint8_t twi_step(uint8_t cr, uint8_t want)
{
    if (!twi_go(cr))
        return TWI_ERR_TIMEOUT;
    uint8_t s = TW_STATUS;
    if (s == want)
        return 0;
    switch (s) {
    case TW_BUS_ERROR:
        return TWI_ERR_BUS;
    case TW_MT_SLA_NACK:
    case TW_MT_DATA_NACK:
    case TW_MT_ARB_LOST:
    case TW_MR_SLA_NACK:
        return s;
    default:
        return 0;
    }
}

static uint8_t twi_begin(uint8_t addr, uint8_t reg)
{
    uint8_t e = twi_step(_BV(TWSTA), TW_START);
    if (e)
        return e;
    TWDR = (uint8_t)(addr << 1);
    e = twi_step(0, TW_MT_SLA_ACK);
    if (e)
        return e;
    TWDR = reg;
    return twi_step(0, TW_MT_DATA_ACK);
}

uint8_t board_twi_write(uint8_t addr, uint8_t reg, uint8_t value)
{
    uint8_t e = twi_begin(addr, reg);
    if (!e) {
        TWDR = value;
        e = twi_step(0, TW_MT_DATA_ACK);
    }
    if (e) {
        twi_abort(e);
        return e;
    }
    TWCR = (uint8_t)(_BV(TWINT) | _BV(TWEN) | _BV(TWSTO));
    return 0;
}

uint8_t board_twi_read(uint8_t addr, uint8_t reg, uint8_t *p, uint8_t n)
{
    uint8_t e = twi_begin(addr, reg);
    if (!e)
        e = twi_step(_BV(TWSTA), TW_REP_START);
    if (!e) {
        TWDR = (uint8_t)((addr << 1) | 1u);
        e = twi_step(0, TW_MR_SLA_ACK);
    }
    while (!e && n) {
        n--;
        e = twi_step(n ? _BV(TWEA) : 0, n ? TW_MR_DATA_ACK : TW_MR_DATA_NACK);
        if (!e)
            *p++ = TWDR;
    }
    if (e) {
        twi_abort(e);
        return e;
    }
    TWCR = (uint8_t)(_BV(TWINT) | _BV(TWEN) | _BV(TWSTO));
    return 0;
}
