"""bullet_therapy: discomfort maps for robotic shoulder physiotherapy, simulated in PyBullet.

The science (shoulder kinematics, the map, tasks, metrics, the beep schedule, the simulated
participant) is pure numpy; the shell (PyBullet world, devices, audio, files, GUI, command
line) is kept thin around it. See README.md and DESIGN.md.
"""

__version__ = "0.1.0"
