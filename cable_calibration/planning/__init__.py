"""Where the robot should go: the criterion poses are chosen by, a planned campaign, and the
next poses on-line.

- :mod:`.criterion`: the mean platform-pose variance a geometry's covariance leaves over the
  workspace (I-optimality) and the information's log-determinant (D-optimality).
- :mod:`.selection`: what each candidate pose brings, the greedy design over an ensemble.
- :mod:`.candidates`: random feasible poses of the workspace, at every geometry of an ensemble.
- :mod:`.tour`: a short tour through a campaign's poses.
- :mod:`.campaign`: the ``plan`` command's campaign, compared with random and condition-number designs.
- :mod:`.guidance`: the node's next poses, given its window (change-aware).

Pure numerics: it imports the model and the estimation rooms, nothing of the loop, files or ROS.
"""
