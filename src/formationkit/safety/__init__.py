"""Safe formations (issue 25): the vehicles' separation and collisions in every chapter, and the safety filter.

:mod:`.separation` finds nearest vehicles and colliding pairs at every saved time (one k-d tree),
:mod:`.monitor` records them in a run's Dataset and metrics, :mod:`.cbf` is the distributed
barrier-certificate filter of chapter 4's commands.
"""
