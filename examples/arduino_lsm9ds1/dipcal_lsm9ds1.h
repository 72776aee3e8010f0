/* dipcal_lsm9ds1.h -- read an LSM9DS1 and apply a dipcal calibration (plain C99).
 *
 * The sketch (arduino_lsm9ds1.ino) gives two I2C functions; everything else is here, so
 * the same code is compiled and tested as plain C on a PC (tests/host/test_export.py,
 * test_arduino_example_logic_as_plain_c).
 * It sets the ranges the calibration was made with (DIPCAL_ACCEL_RANGE_G,
 * DIPCAL_MAG_RANGE_GAUSS) and converts counts with the datasheet sensitivities dipcal's
 * logger used (DIPCAL_ACCEL_UNITS_PER_LSB, DIPCAL_MAG_UNITS_PER_LSB).
 * The accelerometer runs at the calibration's data rate (DIPCAL_ACCEL_ODR_HZ) when it
 * records one, else 119 Hz.  All functions are static inline: any number of C files may
 * include it.  Include "dipcal_calibration.h" (from `dipcal export CALIB.json --to c`) first.
 * With a gyro calibration (DIPCAL_HAS_GYRO) the gyroscope runs too, at the accelerometer's
 * rate and the calibration's range (the chip then clocks both from the gyro's ODR, as dipcal's
 * logger recorded them), and dipcal_lsm9ds1_read_gyro reads it in DIPCAL_GYRO_UNIT.
 */
#ifndef DIPCAL_LSM9DS1_H
#define DIPCAL_LSM9DS1_H

#ifndef DIPCAL_CALIBRATION_H
#error "include dipcal_calibration.h (dipcal export CALIB.json --to c) before dipcal_lsm9ds1.h"
#endif
#if !defined(DIPCAL_ACCEL_UNITS_PER_LSB) || !defined(DIPCAL_MAG_UNITS_PER_LSB)
#error "this calibration does not record the LSM9DS1 sensitivities; re-fit a log recorded by dipcal"
#endif
#if !defined(DIPCAL_ACCEL_RANGE_G) || !defined(DIPCAL_MAG_RANGE_GAUSS)
#error "this calibration does not record the LSM9DS1 ranges (DIPCAL_ACCEL_RANGE_G, DIPCAL_MAG_RANGE_GAUSS); re-fit a log recorded by dipcal"
#endif
#if defined(DIPCAL_HAS_GYRO) && DIPCAL_HAS_GYRO && (!defined(DIPCAL_GYRO_RANGE_DPS) || !defined(DIPCAL_GYRO_UNITS_PER_LSB))
#error "this gyro calibration does not record the LSM9DS1 gyro range (DIPCAL_GYRO_RANGE_DPS); re-fit a log recorded by dipcal"
#endif
#ifndef DIPCAL_HAS_GYRO
#define DIPCAL_HAS_GYRO 0   /* a header exported before the gyro existed */
#endif

#define DIPCAL_XG_ADDR 0x6B     /* 0x6A with SDO_AG low */
#define DIPCAL_MAG_ADDR 0x1E    /* 0x1C with SDO_M low */
#define DIPCAL_WHO_AM_I 0x0F
#define DIPCAL_CTRL_REG1_G 0x10
#define DIPCAL_OUT_X_L_G 0x18
#define DIPCAL_CTRL_REG6_XL 0x20
#define DIPCAL_CTRL_REG8 0x22
#define DIPCAL_OUT_X_L_XL 0x28
#define DIPCAL_CTRL_REG1_M 0x20
#define DIPCAL_CTRL_REG2_M 0x21
#define DIPCAL_CTRL_REG3_M 0x22
#define DIPCAL_CTRL_REG4_M 0x23
#define DIPCAL_OUT_X_L_M 0x28
#define DIPCAL_MAG_AUTO_INC 0x80   /* magnetometer: sub-address MSB for multi-byte reads */

/* Board I/O: return 0 on success. */
typedef int (*dipcal_i2c_write_fn)(unsigned char addr, unsigned char reg, unsigned char value);
typedef int (*dipcal_i2c_read_fn)(unsigned char addr, unsigned char reg, unsigned char *buf, unsigned char n);

/* FS bits (CTRL_REG6_XL bits 4:3, CTRL_REG2_M bits 6:5) for the calibration's ranges. */
static inline unsigned char dipcal_accel_fs_bits(void)
{
    switch (DIPCAL_ACCEL_RANGE_G) {
    case 16: return 1;
    case 4: return 2;
    case 8: return 3;
    default: return 0;   /* 2 g */
    }
}

static inline unsigned char dipcal_mag_fs_bits(void)
{
    switch (DIPCAL_MAG_RANGE_GAUSS) {
    case 8: return 1;
    case 12: return 2;
    case 16: return 3;
    default: return 0;   /* 4 gauss */
    }
}

#if DIPCAL_HAS_GYRO
/* FS_G bits (CTRL_REG1_G bits 4:3) for the calibration's gyro range. */
static inline unsigned char dipcal_gyro_fs_bits(void)
{
    switch (DIPCAL_GYRO_RANGE_DPS) {
    case 500: return 1;
    case 2000: return 3;
    default: return 0;   /* 245 dps */
    }
}
#endif

/* ODR_XL bits (CTRL_REG6_XL bits 7:5): the calibration's accel data rate, else 119 Hz. */
static inline unsigned char dipcal_accel_odr_bits(void)
{
#ifdef DIPCAL_ACCEL_ODR_HZ
    float hz = (float)(DIPCAL_ACCEL_ODR_HZ);
    if (hz < 30.0f) return 1;    /* 10 Hz */
    if (hz < 85.0f) return 2;    /* 50 Hz */
    if (hz < 180.0f) return 3;   /* 119 Hz */
    if (hz < 350.0f) return 4;   /* 238 Hz */
    if (hz < 700.0f) return 5;   /* 476 Hz */
    return 6;                    /* 952 Hz */
#else
    return 3;                    /* 119 Hz */
#endif
}

/* Check both WHO_AM_I and configure: accel (and gyro, DIPCAL_HAS_GYRO) at dipcal_accel_odr_bits(),
 * mag 80 Hz ultra-high-performance, continuous.  Returns 0, or -1 (no answer) / -2 (not an LSM9DS1). */
static inline int dipcal_lsm9ds1_begin(dipcal_i2c_write_fn wr, dipcal_i2c_read_fn rd)
{
    unsigned char id = 0;
    if (rd(DIPCAL_XG_ADDR, DIPCAL_WHO_AM_I, &id, 1) != 0) return -1;
    if (id != 0x68) return -2;
    if (rd(DIPCAL_MAG_ADDR, DIPCAL_WHO_AM_I, &id, 1) != 0) return -1;
    if (id != 0x3D) return -2;
    if (wr(DIPCAL_XG_ADDR, DIPCAL_CTRL_REG8, 0x44) != 0) return -1;          /* BDU, IF_ADD_INC */
    if (wr(DIPCAL_XG_ADDR, DIPCAL_CTRL_REG6_XL,
           (unsigned char)(((unsigned)dipcal_accel_odr_bits() << 5) | ((unsigned)dipcal_accel_fs_bits() << 3))) != 0) return -1;
#if DIPCAL_HAS_GYRO
    /* the 10 and 50 Hz accel codes are 14.9 and 59.5 Hz for the pair: the same code */
    if (wr(DIPCAL_XG_ADDR, DIPCAL_CTRL_REG1_G,
           (unsigned char)(((unsigned)dipcal_accel_odr_bits() << 5) | ((unsigned)dipcal_gyro_fs_bits() << 3))) != 0) return -1;
#endif
    if (wr(DIPCAL_MAG_ADDR, DIPCAL_CTRL_REG1_M, (3u << 5) | (7u << 2)) != 0) return -1;  /* UHP, 80 Hz */
    if (wr(DIPCAL_MAG_ADDR, DIPCAL_CTRL_REG2_M, (unsigned char)(dipcal_mag_fs_bits() << 5)) != 0) return -1;
    if (wr(DIPCAL_MAG_ADDR, DIPCAL_CTRL_REG3_M, 0x00) != 0) return -1;      /* continuous */
    if (wr(DIPCAL_MAG_ADDR, DIPCAL_CTRL_REG4_M, 3u << 2) != 0) return -1;   /* Z UHP */
    return 0;
}

static inline float dipcal_s16(const unsigned char *p)
{
    int v = (int)p[0] | ((int)p[1] << 8);
    if (v >= 32768) v -= 65536;
    return (float)v;
}

/* One reading in the calibration's units (DIPCAL_ACCEL_UNIT, DIPCAL_MAG_UNIT); 0 or -1. */
static inline int dipcal_lsm9ds1_read(dipcal_i2c_read_fn rd, float accel[3], float mag[3])
{
    unsigned char buf[6];
    int i;
    if (rd(DIPCAL_XG_ADDR, DIPCAL_OUT_X_L_XL, buf, 6) != 0) return -1;
    for (i = 0; i < 3; i++) accel[i] = dipcal_s16(buf + 2 * i) * DIPCAL_ACCEL_UNITS_PER_LSB;
    if (rd(DIPCAL_MAG_ADDR, DIPCAL_OUT_X_L_M | DIPCAL_MAG_AUTO_INC, buf, 6) != 0) return -1;
    for (i = 0; i < 3; i++) mag[i] = dipcal_s16(buf + 2 * i) * DIPCAL_MAG_UNITS_PER_LSB;
    return 0;
}

#if DIPCAL_HAS_GYRO
/* One gyro reading in DIPCAL_GYRO_UNIT (raw: calibrate it with dipcal_apply_gyro); 0 or -1. */
static inline int dipcal_lsm9ds1_read_gyro(dipcal_i2c_read_fn rd, float gyro[3])
{
    unsigned char buf[6];
    int i;
    if (rd(DIPCAL_XG_ADDR, DIPCAL_OUT_X_L_G, buf, 6) != 0) return -1;
    for (i = 0; i < 3; i++) gyro[i] = dipcal_s16(buf + 2 * i) * DIPCAL_GYRO_UNITS_PER_LSB;
    return 0;
}
#endif

/* The line the sketch prints, same fields as `dipcal live --json`. */
typedef struct {
    float f[3], b[3];
    float heading_deg, pitch_deg, roll_deg, dip_deg, f_norm, b_norm;
} dipcal_reading;

static inline void dipcal_compute(const float accel[3], const float mag[3], dipcal_reading *r)
{
    dipcal_apply(accel, mag, r->f, r->b);
    r->heading_deg = dipcal_heading_deg(r->f, r->b);
    r->dip_deg = dipcal_dip_deg(r->f, r->b);
    dipcal_pitch_roll_deg(r->f, &r->pitch_deg, &r->roll_deg);
    r->f_norm = sqrtf(r->f[0] * r->f[0] + r->f[1] * r->f[1] + r->f[2] * r->f[2]);
    r->b_norm = sqrtf(r->b[0] * r->b[0] + r->b[1] * r->b[1] + r->b[2] * r->b[2]);
}

#endif /* DIPCAL_LSM9DS1_H */
