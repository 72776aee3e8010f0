// dipcal on an Arduino: an LSM9DS1 on I2C, calibrated by dipcal, prints heading and tilt.
//
// 1. dipcal export calibration.json --to c -o dipcal_calibration.h   (into this folder)
// 2. Open this sketch, upload, open the serial monitor at 115200 baud.
// Wiring: SDA/SCL of the breakout to the board's I2C pins, 3V3 and GND (the LSM9DS1
// is a 3.3 V part: use a level shifter on a 5 V board).  Addresses 0x6B and 0x1E.
// The heading is of the board's +x axis (the accelerometer's), clockwise from magnetic
// north; #define DIPCAL_DECLINATION_DEG before the include for true north.
// With a gyro calibration it also prints the calibrated angular rate w (accelerometer
// axes, DIPCAL_GYRO_UNIT): the numbers an orientation filter (Madgwick, Mahony) takes.

#include <Wire.h>
#include "dipcal_calibration.h"
#include "dipcal_lsm9ds1.h"

static int wire_write(unsigned char addr, unsigned char reg, unsigned char value)
{
    Wire.beginTransmission(addr);
    Wire.write(reg);
    Wire.write(value);
    return Wire.endTransmission() == 0 ? 0 : -1;
}

static int wire_read(unsigned char addr, unsigned char reg, unsigned char *buf, unsigned char n)
{
    Wire.beginTransmission(addr);
    Wire.write(reg);
    if (Wire.endTransmission(false) != 0) return -1;
    if (Wire.requestFrom((int)addr, (int)n) != n) return -1;
    for (unsigned char i = 0; i < n; i++) buf[i] = (unsigned char)Wire.read();
    return 0;
}

void setup()
{
    Serial.begin(115200);
    Wire.begin();
    int rc = dipcal_lsm9ds1_begin(wire_write, wire_read);
    if (rc != 0) {
        Serial.println(rc == -1 ? "ERROR no LSM9DS1 at 0x6B/0x1E: check the wiring"
                                : "ERROR the chip at 0x6B/0x1E is not an LSM9DS1");
        while (1) delay(1000);
    }
    Serial.print("INFO dipcal calibration for ");
    Serial.println(DIPCAL_SENSOR);
}

void loop()
{
    float accel[3], mag[3];
    dipcal_reading r;
    if (dipcal_lsm9ds1_read(wire_read, accel, mag) != 0) {
        Serial.println("ERROR I2C read failed");
        delay(500);
        return;
    }
    dipcal_compute(accel, mag, &r);
    Serial.print("heading_deg=");
    Serial.print(r.heading_deg, 1);
    Serial.print(" pitch_deg=");
    Serial.print(r.pitch_deg, 1);
    Serial.print(" roll_deg=");
    Serial.print(r.roll_deg, 1);
    Serial.print(" dip_deg=");
    Serial.print(r.dip_deg, 1);
    Serial.print(" f=");
    Serial.print(r.f_norm, 3);
    Serial.print(" b=");
    Serial.print(r.b_norm, 3);
#if DIPCAL_HAS_GYRO
    float gyro[3], w[3];
    if (dipcal_lsm9ds1_read_gyro(wire_read, gyro) == 0) {
        dipcal_apply_gyro(gyro, w);
        Serial.print(" w=");
        for (int i = 0; i < 3; i++) {
            Serial.print(w[i], 2);
            Serial.print(i < 2 ? "," : "");
        }
        Serial.print(" gyro_unit=");
        Serial.print(DIPCAL_GYRO_UNIT);
    }
#endif
    Serial.println();
    delay(100);  // about 10 Hz
}
