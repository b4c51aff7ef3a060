"""hyperdrive.terrain"""
