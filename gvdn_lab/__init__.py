"""gvdn_lab: the lab side, what runs on the lab's ROS 2 machine as well as in the simulation.

Python 3.10 or later with the standard library and numpy only (ROS 2 Humble's Python): no MuJoCo, no
torch, no gymnasium, and no import of ``gvdn`` or ``sim2real``. Every module imports only its siblings,
so the package can be copied as it is into an exported plan folder and run there.
"""
