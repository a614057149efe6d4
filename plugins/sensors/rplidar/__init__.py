"""Slamtec RPLIDAR A2 ("Silan-A2"): protocol codec, revolution assembly, serial driver and pty fake.

Facts: ../shared/docs/reference/hardware.md section 1. Layers, each usable alone:
``protocol`` (bytes <-> typed values, streaming decoders that resynchronise), ``revolution``
(measurements -> revolutions -> 720-slot LaserScan in REP-103), ``client`` (request/response over a
:class:`~trenchbot.plugins.sensors.serial_link.SerialLink`), ``driver`` (the ``rplidar`` device
plugin: background thread, reconnection) and ``fake`` (the device itself, on a pseudo-terminal).
"""
