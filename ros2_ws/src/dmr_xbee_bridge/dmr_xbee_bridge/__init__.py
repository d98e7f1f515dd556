"""XBee API-frame serial protocol, torque-to-voltage motor map, the xbee_bridge node and the robot-side link emulator."""
