"""InvenSense MPU6050 over I2C (smbus2): register map, driver, register-level fake bus (hardware.md 2)."""
