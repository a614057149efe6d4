"""The environmental sensor board (gas, temperature, humidity, water level) over Modbus RTU.

``registers`` is the board's register map (also in docs/hardware.md), ``modbus_rtu`` the RTU
framing and CRC used by the fake slave, ``driver`` the ``env-modbus`` plugin (minimalmodbus as the
master), ``fake`` the board on a pseudo-terminal.
"""
