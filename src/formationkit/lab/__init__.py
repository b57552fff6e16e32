"""From simulation to the lab and back: a run's trajectories out to Crazyswarm2, ROS 2 bags, MCAP, CSV and
MATLAB, and a real flight log in as a run directory (``formationkit export`` / ``formationkit import``).

Modules, one job each:

* :mod:`~formationkit.lab.tracks`: what a run directory's vehicles did (positions, velocities, yaw, the
  formation error), read from ``trajectory.nc`` through the run readers;
* :mod:`~formationkit.lab.polynomial`: a piecewise 7th-degree polynomial fitted to a sampled trajectory;
* :mod:`~formationkit.lab.crazyswarm`: Crazyswarm's ``uav_trajectory`` CSVs, the ground robots' pose CSVs
  and their manifest;
* :mod:`~formationkit.lab.tables`: one tidy CSV table and a MATLAB file;
* :mod:`~formationkit.lab.ros`: the ROS 2 messages (``rosbags``' type store) and the optional extra's check;
* :mod:`~formationkit.lab.rosbag`: a ROS 2 bag (``rosbags``);
* :mod:`~formationkit.lab.foxglove`: an MCAP file for Foxglove (``mcap``);
* :mod:`~formationkit.lab.logs`: a flight log (bag, MCAP, CSV) read into per-agent samples;
* :mod:`~formationkit.lab.importer`: those samples as a run directory of a scenario.
"""
