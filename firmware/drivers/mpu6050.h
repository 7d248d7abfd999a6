/* MPU-6050 rate gyro over TWI (portable, on the board's TWI functions).
 *
 * Only the yaw axis is used: GYRO_ZOUT_H/L, full scale +-250 deg/s (GYRO_CONFIG FS_SEL = 0),
 * 131 LSB per deg/s. Mounted Z up, a positive reading is a counter-clockwise turn seen from
 * above, which is REP-103's sign: no sign change is needed.
 */
#ifndef CP_MPU6050_H
#define CP_MPU6050_H

#include <stdint.h>

#define MPU6050_ADDR 0x68           /* AD0 low */
#define MPU6050_GYRO_CONFIG 0x1B
#define MPU6050_GYRO_ZOUT_H 0x47
#define MPU6050_PWR_MGMT_1 0x6B
#define MPU6050_WHO_AM_I 0x75
#define MPU6050_WHO_AM_I_VALUE 0x68
#define MPU6050_PWR_CLK_PLL_X 0x01  /* awake, clocked from the X gyro PLL (datasheet advice) */
#define MPU6050_FS_250 0x00

/* Gyro scale: 1 LSB = 1/131 deg/s = 133.2 urad/s. As a ratio of small integers for the
 * telemetry conversion: urad/s = raw * MPU6050_URAD_NUM / MPU6050_URAD_DEN
 * (pi / 180 / 131 * 1e6 = 133.2312; 10658 / 80 = 133.225, 0.005 % off). */
#define MPU6050_URAD_NUM 10658L
#define MPU6050_URAD_DEN 80L

/* Wake the chip and set the range; returns 0 if WHO_AM_I answered 0x68, else an error
 * code (the failing TWI status, or 1 for a wrong WHO_AM_I). */
uint8_t mpu6050_init(void);

/* Read the yaw rate; returns 0 and the raw reading, else the TWI error. */
uint8_t mpu6050_read_z(int16_t *raw);

#endif
