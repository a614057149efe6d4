"""The crawler's chassis controller (embedded sub-processor): binary serial protocol, driver, pty fake.

The protocol is specified in docs/hardware.md ("Chassis controller protocol") and implemented in
``protocol`` (codec, shared by the driver and the fake); ``odometry`` turns encoder counts into
wheel odometry; ``driver`` is the ``chassis-serial`` actuator plugin; ``fake`` is the board.
"""
