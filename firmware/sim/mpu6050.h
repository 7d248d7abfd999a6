/* MPU-6050 as a TWI slave of a simulated AVR: WHO_AM_I, PWR_MGMT_1 (SLEEP), GYRO_CONFIG
 * (FS_SEL), the sensor data registers 0x3B..0x48 (accel, temperature, gyro; big-endian,
 * latched at the start of each read burst like the chip's shadow registers), register
 * pointer auto-increment. The yaw rate (about the chip's Z axis, + counter-clockwise seen
 * from above with Z up) is set by the harness. */
#ifndef CP_MPU6050_H
#define CP_MPU6050_H

#include <stdint.h>
#include <sim_avr.h>

typedef struct mpu6050 {
	avr_t *avr;
	avr_irq_t *irq;          /* [0] input to the TWI, [1] output from it */
	uint8_t addr;            /* 7-bit */
	uint8_t reg[128];
	uint8_t shadow[128];
	int selected, ptr_set, writing;
	uint8_t ptr;
	double yaw_rate_dps;
	uint32_t reads, writes, nacks;
} mpu6050_t;

void mpu6050_attach(mpu6050_t *m, avr_t *avr, uint8_t addr7);
void mpu6050_set_yaw_rate(mpu6050_t *m, double deg_per_s);
/* the raw GYRO_ZOUT the chip reports for the rate, at the current FS_SEL */
int16_t mpu6050_gyro_z_raw(const mpu6050_t *m);

#endif
