"""hyperdrive.simulation"""
