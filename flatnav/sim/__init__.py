"""The simulated world, apart from the flight software: the vehicle of eq. 1 stepped in
time with its gusts (``simulation``), the camera's view of the ground (``render``,
``ground``), the video link's faults (``link_faults``) and the emulated IMU and barometer
(``sensors``).

The flight software (control, estimator, planner, vision, mission, radio) never imports
this package: it meets the world only through messages, as on the real vehicle (the
import-linter contract in pyproject.toml, checked by tests/test_layering.py). What both
sides share are the models: eq. 1 (flatnav/dynamics.py), the sensors' measurement models
(flatnav/sensors.py), the camera (flatnav/camera.py) and the vehicle's link-loss rule
(flatnav/vehicle_link.py).
"""
