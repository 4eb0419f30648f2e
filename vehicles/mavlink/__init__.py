"""The MAVLink transport of a vehicle: the UDP link and byte streams, the codec, message signing
and endpoints by URL. Imports no other room of ``vehicles``.
"""
