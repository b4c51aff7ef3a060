"""hyperdrive.report"""
