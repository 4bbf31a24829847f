"""The controller process: the control code under test, talking MAVLink to the vehicle.

``node.ControllerNode`` is sans-IO (MAVLink messages in, messages out, time injected);
``process.ControllerProcess`` gives it a link (any pymavlink-style connection string) and a loop.
"""
