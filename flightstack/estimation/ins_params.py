"""Parameters of the inertial navigation filter (:mod:`flightstack.estimation.ins`), prefix ``EK_``.

Noise figures are the filter's model of the sensors, in SI units: white-noise *densities* for the IMU
(per-sample σ = density × √rate), bias random-walk densities, and 1σ measurement noises. The defaults
describe the SITL sensors (``sitl/imu.py``, ``gps.py``, ``baro.py``, ``mag.py``, ``airspeed.py``): the
gyro as it is and the accelerometer with 20 % margin (vibration on a real airframe; a larger IMU margin left
the attitude under-confident against truth, NEES in ``bench/bench_ins.py``), GPS velocity as it is (it sets
the position's random walk, and the NEES is sensitive to it: 0.1 m/s instead of 0.08 takes the position +
velocity NEES from 6.4 to 5.3), the other aiding sensors with margin. For a real vehicle, set them from its
datasheets and a logged flight's innovations.
Gates are in standard deviations of the innovation (EKF3's ``*_I_GATE`` / 100).
"""

from __future__ import annotations

from flightstack.params import ParamDef as P

INS_PARAMS = [
    # filter structure
    P("EK_PRED_RATE", 80.0, 20.0, 400.0, "Hz", "covariance prediction and fusion rate (IMU deltas accumulated)"),
    P("EK_GPS_DELAY", 0.15, 0.0, 0.5, "s", "GPS latency: fusion horizon delay behind the IMU (0: ignore latency)"),
    P("EK_OUT_TAU", 0.15, 0.01, 2.0, "s", "output predictor time constant pulling it onto the delayed filter"),
    # IMU process noise
    P("EK_GYR_NSE", 1.4e-4, 1e-6, 0.1, "rad/s/sqrt(Hz)", "gyro white-noise density"),
    P("EK_ACC_NSE", 1.2e-3, 1e-5, 1.0, "m/s^2/sqrt(Hz)", "accelerometer white-noise density"),
    P("EK_GBIAS_NSE", 4.0e-5, 0.0, 0.01, "rad/s^2/sqrt(Hz)", "gyro bias random-walk density"),
    P("EK_ABIAS_NSE", 1.0e-3, 0.0, 0.1, "m/s^3/sqrt(Hz)", "accelerometer bias random-walk density"),
    P("EK_BBIAS_NSE", 0.02, 0.0, 1.0, "m/s/sqrt(Hz)", "barometer offset random-walk density"),
    # measurement noise
    P("EK_GPS_P_NSE", 0.1, 0.01, 10.0, "m", "GPS horizontal position white-noise floor (1 sigma, or eph if larger)"),
    P("EK_GPS_H_NSE", 0.2, 0.01, 20.0, "m", "GPS vertical position white-noise floor (1 sigma, or epv if larger)"),
    P("EK_GPS_V_NSE", 0.08, 0.01, 5.0, "m/s", "GPS horizontal velocity noise (1 sigma)"),
    P("EK_GPS_VD_NSE", 0.15, 0.01, 5.0, "m/s", "GPS vertical velocity noise (1 sigma)"),
    P("EK_GPSB_SD", 0.4, 0.0, 10.0, "m", "GPS correlated horizontal position error, stationary 1 sigma"),
    P("EK_GPSB_VSD", 0.8, 0.0, 20.0, "m", "GPS correlated vertical position error, stationary 1 sigma"),
    P("EK_GPSB_TAU", 60.0, 1.0, 3600.0, "s", "GPS correlated position error time constant"),
    P("EK_BARO_NSE", 0.1, 0.01, 10.0, "m", "barometric height noise (1 sigma)"),
    # 3x the SITL compass's 3 mG: margin for what a real compass adds (motor currents, soft iron); the heading
    # also measures tilt, with a gain of tan(inclination) (~2 here). The 1-sigma heading noise is 2.6 deg of
    # the 0.22 G horizontal field: a 30 deg compass fault fails the 5-sigma gate.
    P("EK_MAG_NSE", 0.01, 0.0005, 0.5, "gauss", "magnetometer noise per axis (1 sigma)"),
    P("EK_MAG_DEC", 3.0, -180.0, 180.0, "deg", "magnetic declination, east positive"),
    P("EK_TAS_NSE", 0.5, 0.05, 10.0, "m/s", "true airspeed noise (1 sigma)"),
    P("EK_WIND_NSE", 0.1, 0.0, 5.0, "m/s^2/sqrt(Hz)", "wind random-walk density (once airspeed is fused)"),
    P("EK_WIND_INIT", 2.0, 0.1, 20.0, "m/s", "wind uncertainty (1 sigma) when airspeed fusion starts"),
    P("EK_BETA_NSE", 0.1, 0.01, 1.0, "rad", "synthetic sideslip noise (1 sigma): a fixed wing flies with little slip"),
    P("EK_ARSP_MIN", 5.0, 0.0, 50.0, "m/s", "airspeed fused only above this (pitot unreliable when slow)"),
    P("EK_FAKE_P_NSE", 0.5, 0.05, 50.0, "m", "zero-position noise fused on the ground before the GPS origin"),
    # innovation gates and recovery
    P("EK_POS_GATE", 5.0, 1.0, 100.0, "sigma", "GPS position innovation gate"),
    P("EK_VEL_GATE", 5.0, 1.0, 100.0, "sigma", "GPS velocity innovation gate"),
    P("EK_HGT_GATE", 5.0, 1.0, 100.0, "sigma", "height (baro and GPS) innovation gate"),
    P("EK_MAG_GATE", 5.0, 1.0, 100.0, "sigma", "magnetometer heading innovation gate"),
    P("EK_TAS_GATE", 5.0, 1.0, 100.0, "sigma", "airspeed innovation gate"),
    P("EK_RETRY_S", 5.0, 0.5, 60.0, "s", "a sensor rejected this long is reset onto (position, velocity, height)"),
    # GPS quality and timeouts
    P("EK_GPS_MIN_SAT", 6, 4, 30, "", "satellites needed for a usable fix", integer=True),
    P("EK_GPS_MAX_EPH", 5.0, 0.1, 100.0, "m", "largest reported horizontal accuracy for a usable fix"),
    P("EK_POS_TOUT", 5.0, 0.5, 60.0, "s", "no GPS fused this long: position invalid, GPS lost"),
    P("EK_HLTH_TOUT", 15.0, 1.0, 300.0, "s", "dead reckoning this long after losing GPS: filter unhealthy"),
    # initial uncertainty, alignment, convergence and divergence
    P("EK_ALIGN_TIME", 1.0, 0.1, 10.0, "s", "stationary averaging time for the ground alignment"),
    P("EK_ALIGN_GYR", 0.1, 0.01, 1.0, "rad/s", "largest gyro rate counted as stationary for alignment"),
    P("EK_ALIGN_ACC", 0.5, 0.05, 5.0, "m/s^2", "largest |accel| - g counted as stationary for alignment"),
    P("EK_YAW_INIT", 5.0, 0.1, 180.0, "deg", "initial yaw uncertainty (1 sigma) after alignment"),
    P("EK_GBIAS_INIT", 0.01, 0.0, 0.5, "rad/s", "initial gyro bias uncertainty (1 sigma)"),
    P("EK_ABIAS_INIT", 0.1, 0.0, 2.0, "m/s^2", "initial accelerometer bias uncertainty (1 sigma)"),
    P("EK_CONV_POS", 1.0, 0.05, 50.0, "m", "converged: horizontal position 1 sigma below this"),
    P("EK_CONV_VEL", 0.3, 0.01, 10.0, "m/s", "converged: velocity 1 sigma below this"),
    P("EK_CONV_TILT", 3.0, 0.1, 30.0, "deg", "converged: roll/pitch 1 sigma below this"),
    P("EK_CONV_YAW", 5.0, 0.1, 90.0, "deg", "converged: yaw 1 sigma below this"),
    P("EK_CONV_TIME", 1.0, 0.0, 60.0, "s", "converged: GPS fused continuously at least this long"),
    P("EK_GSF_YAW_ERR", 15.0, 1.0, 180.0, "deg", "yaw reset onto the compass-free yaw estimator beyond this disagreement"),
    P("EK_GSF_RST_MAX", 2, 0, 10, "", "most emergency yaw resets per flight (0: never)", integer=True),
    P("EK_DIV_TILT", 15.0, 1.0, 90.0, "deg", "diverged: roll/pitch 1 sigma above this (filter unhealthy)"),
]
