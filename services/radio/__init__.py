"""The radio service: thrust commands to the joystick card over a serial link, with failsafes
(node.py: the bus side; driver.py: the port and its writer thread; flatnav/radio.py: the logic)."""
