"""hyperdrive.registration"""
