"""hyperdrive.pipeline"""
