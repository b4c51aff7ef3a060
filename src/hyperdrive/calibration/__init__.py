"""hyperdrive.calibration"""
