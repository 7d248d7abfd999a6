/* The robot's constants, compiled into the base images and reported in CHALLENGE and
 * ROBOT_INFO; the bridge checks them against its drive.* parameters at every handshake.
 * Override any of them on the make command line: make -C firmware ROBOT_MICROSTEPS=16 */
#ifndef CP_ROBOT_CONFIG_H
#define CP_ROBOT_CONFIG_H

#include "stepper.h"

#ifndef ROBOT_STEPS_PER_REV
#define ROBOT_STEPS_PER_REV 200         /* full steps per motor revolution (1.8 deg) */
#endif
#ifndef ROBOT_MICROSTEPS
#define ROBOT_MICROSTEPS 8              /* the drivers' microstep pins (docs/firmware.md) */
#endif
#ifndef ROBOT_WHEEL_RADIUS_10UM
#define ROBOT_WHEEL_RADIUS_10UM 3300    /* 33 mm */
#endif
#ifndef ROBOT_HALF_TRACK_10UM
#define ROBOT_HALF_TRACK_10UM 9000      /* 90 mm */
#endif
#ifndef ROBOT_MAX_STEP_RATE
#define ROBOT_MAX_STEP_RATE STEP_RATE_HARD_MAX            /* [steps/s] */
#endif
#ifndef ROBOT_MAX_STEP_ACCEL_10
#define ROBOT_MAX_STEP_ACCEL_10 (STEP_ACCEL_HARD_MAX / 10) /* [10 steps/s^2] */
#endif

#define FW_MAJOR 2
#define FW_MINOR 0

#if ROBOT_MAX_STEP_RATE > STEP_RATE_HARD_MAX || ROBOT_MAX_STEP_ACCEL_10 * 10 > STEP_ACCEL_HARD_MAX
#error "ROBOT_MAX_STEP_RATE / ROBOT_MAX_STEP_ACCEL_10 above the step generator's hard limits"
#endif

#endif
