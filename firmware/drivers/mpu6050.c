/* MPU-6050 driver; see mpu6050.h. */
#include "mpu6050.h"

#include "board.h"

uint8_t mpu6050_init(void)
{
    uint8_t who = 0;
    uint8_t err = board_twi_write(MPU6050_ADDR, MPU6050_PWR_MGMT_1, MPU6050_PWR_CLK_PLL_X);
    if (!err)
        err = board_twi_write(MPU6050_ADDR, MPU6050_GYRO_CONFIG, MPU6050_FS_250);
    if (!err)
        err = board_twi_read(MPU6050_ADDR, MPU6050_WHO_AM_I, &who, 1);
    if (!err && who != MPU6050_WHO_AM_I_VALUE)
        err = 1;
    return err;
}

uint8_t mpu6050_read_z(int16_t *raw)
{
    uint8_t b[2];
    uint8_t err = board_twi_read(MPU6050_ADDR, MPU6050_GYRO_ZOUT_H, b, 2);
    if (!err)
        *raw = (int16_t)(((uint16_t)b[0] << 8) | b[1]);
    return err;
}
