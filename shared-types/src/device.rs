//! Data-sheet scale factors of the devices the chain reads (and the plant emulates). The
//! acquisition stage's converters default to these; another device changes acquisition's config.

/// Standard gravity used by IMU data sheets, m/s².
pub const STANDARD_G: f64 = 9.806_65;
/// Accelerometer counts per g (±16 g range).
pub const ACCEL_COUNTS_PER_G: f64 = 2048.0;
/// Gyroscope counts per °/s (±2000 °/s range).
pub const GYRO_COUNTS_PER_DPS: f64 = 16.4;
/// Magnetometer tesla per count (0.15 µT).
pub const MAG_TESLA_PER_COUNT: f64 = 0.15e-6;
/// What one arbitrary unit of an Xsens MTi's magnetic field is taken to be, T: the local
/// field's strength where the magnetometer was mapped (50 µT here; a lab sets its own).
pub const MTI_TESLA_PER_AU: f64 = 50e-6;
/// Load-cell newtons per ADC count.
pub const LOAD_NEWTONS_PER_COUNT: f64 = 0.01;
/// EMG volts per ADC count (±10 mV over 16 bits).
pub const EMG_VOLTS_PER_COUNT: f64 = 10e-3 / 32768.0;
/// IMU status bit: accelerometer saturated.
pub const IMU_ACCEL_SATURATED: u16 = 1 << 0;
/// IMU status bit: gyroscope saturated.
pub const IMU_GYRO_SATURATED: u16 = 1 << 1;
