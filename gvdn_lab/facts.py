"""The facts the simulation and the lab share, each defined once here (plain numbers).

The robot's shell is the real Create 3's (342 mm across; ``tests/test_models.py`` holds ``ROBOT_RADIUS``
equal to the collision hull of ``models/turtlebot4``); the cell size is the paper's lab's; the other
figures are this project's thresholds.
"""

from __future__ import annotations

ROBOT_RADIUS = 0.171
"""m: half the Create 3 shell's 0.342 m diameter, the round hull every clearance is measured from."""
DEFAULT_CELL_SIZE = 0.8
"""m: the side of a grid cell in the lab (the paper's lab spaced cells 0.75-0.9 m apart)."""
DEFAULT_MIN_CLEARANCE = 0.05
"""m: the clearance below which a run is unsafe, and the margin by which a robot must have left a cell."""
NEAR_MISS = 0.05
"""m: a clearance below this is a near miss in a sweep's tally, whatever a run's ``--min-clearance``."""
CALIBRATION_TOLERANCE = 0.05
"""m: how far a measured cell centre may lie from the fitted map (fit-layout flags it), and how far a
schedule's waypoint may lie from its cell's centre in the layout."""
CONFIDENCE = 3.0
"""sigmas: a leaver is confirmed clear of a waiter's path when its shell is clear by the margin plus this
many standard deviations of the two robots' combined position uncertainty (one-sided: 0.13 % per release)."""
CONFIRM_DWELL = 0.5
"""s: a leaver counts as confirmed clear only once the test has held this long without a break, so that
testing a noisy, drifting estimate again every tick cannot pass it by chance (a stopped robot that is not
clear is confirmed only by an error excursion lasting this long, not by one sample's)."""
SETTLED_SPEED = 0.05
"""m/s: a robot that has finished its moves counts as standing still in its last cell below this speed."""
