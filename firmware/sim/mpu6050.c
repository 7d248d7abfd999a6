/* MPU-6050 TWI slave model: see mpu6050.h. Register map: MPU-6000/6050 Register Map and
 * Descriptions rev 4.2 (0x1B GYRO_CONFIG, 0x3B..0x48 data, 0x6B PWR_MGMT_1, 0x75 WHO_AM_I). */
#include <math.h>
#include <string.h>

#include <avr_twi.h>
#include <sim_io.h>
#include <sim_irq.h>

#include "mpu6050.h"

enum { GYRO_CONFIG = 0x1B, ACCEL_CONFIG = 0x1C, DATA0 = 0x3B, GYRO_ZOUT_H = 0x47,
       PWR_MGMT_1 = 0x6B, WHO_AM_I = 0x75 };

int16_t mpu6050_gyro_z_raw(const mpu6050_t *m)
{
	static const double lsb_per_dps[4] = { 131.0, 65.5, 32.8, 16.4 };
	double raw = m->yaw_rate_dps * lsb_per_dps[(m->reg[GYRO_CONFIG] >> 3) & 3];
	raw = floor(raw + 0.5);
	if (raw > 32767) raw = 32767;
	if (raw < -32768) raw = -32768;
	return (int16_t)raw;
}

static void put16(uint8_t *r, int at, int16_t v)
{
	r[at] = (uint8_t)((uint16_t)v >> 8);
	r[at + 1] = (uint8_t)v;
}

static void latch(mpu6050_t *m)
{
	memcpy(m->shadow, m->reg, sizeof m->reg);
	if (m->reg[PWR_MGMT_1] & 0x40) {          /* SLEEP: data registers hold reset values */
		memset(m->shadow + DATA0, 0, 14);
		return;
	}
	static const int lsb_per_g[4] = { 16384, 8192, 4096, 2048 };
	put16(m->shadow, DATA0 + 4, (int16_t)lsb_per_g[(m->reg[ACCEL_CONFIG] >> 3) & 3]); /* +1 g on Z */
	put16(m->shadow, DATA0 + 6, (int16_t)((25.0 - 36.53) * 340.0));                  /* 25 degC */
	put16(m->shadow, GYRO_ZOUT_H, mpu6050_gyro_z_raw(m));
}

static void ack(mpu6050_t *m)
{
	avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, m->addr << 1, 1));
}

static void twi_hook(avr_irq_t *irq, uint32_t value, void *param)
{
	mpu6050_t *m = param;
	avr_twi_msg_irq_t v;
	v.u.v = value;
	if (v.u.twi.msg & TWI_COND_STOP)
		m->selected = 0;
	if (v.u.twi.msg & TWI_COND_START) {
		m->selected = (v.u.twi.addr >> 1) == m->addr;
		if (m->selected) {
			m->writing = !(v.u.twi.addr & 1);
			m->ptr_set = 0;
			if (!m->writing)
				latch(m);
			ack(m);
		} else
			m->nacks++;
	}
	if (!m->selected)
		return;
	if (v.u.twi.msg & TWI_COND_WRITE) {
		ack(m);
		if (!m->ptr_set) {
			m->ptr = v.u.twi.data & 0x7F;
			m->ptr_set = 1;
		} else {
			uint8_t r = m->ptr;
			m->writes++;
			if (r == PWR_MGMT_1 && (v.u.twi.data & 0x80)) {   /* DEVICE_RESET */
				memset(m->reg, 0, sizeof m->reg);
				m->reg[PWR_MGMT_1] = 0x40;
				m->reg[WHO_AM_I] = 0x68;
			} else if (r != WHO_AM_I && !(r >= DATA0 && r <= GYRO_ZOUT_H + 1))
				m->reg[r] = v.u.twi.data;
			m->ptr = (m->ptr + 1) & 0x7F;
		}
	}
	if (v.u.twi.msg & TWI_COND_READ) {
		m->reads++;
		uint8_t d = m->shadow[m->ptr];
		m->ptr = (m->ptr + 1) & 0x7F;
		avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, m->addr << 1, d));
	}
}

static const char *irq_names[2] = { [TWI_IRQ_INPUT] = "8>mpu6050.out", [TWI_IRQ_OUTPUT] = "32<mpu6050.in" };

void mpu6050_attach(mpu6050_t *m, avr_t *avr, uint8_t addr7)
{
	memset(m, 0, sizeof *m);
	m->avr = avr;
	m->addr = addr7;
	m->reg[PWR_MGMT_1] = 0x40;
	m->reg[WHO_AM_I] = 0x68;
	memcpy(m->shadow, m->reg, sizeof m->reg);
	m->irq = avr_alloc_irq(&avr->irq_pool, 0, 2, irq_names);
	avr_irq_register_notify(m->irq + TWI_IRQ_OUTPUT, twi_hook, m);
	avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), m->irq + TWI_IRQ_OUTPUT);
	avr_connect_irq(m->irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
}

void mpu6050_set_yaw_rate(mpu6050_t *m, double deg_per_s)
{
	m->yaw_rate_dps = deg_per_s;
}
