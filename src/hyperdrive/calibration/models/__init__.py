"""hyperdrive.calibration.models"""
