"""Stage 5, optimal control: problems declared on one layer, transcribed once, solved with Ipopt.

* :mod:`~rail_ocp.ocp.settings`: the transcription's and Ipopt's settings, and Ipopt's options.
* :mod:`~rail_ocp.ocp.defaults`: the settings the line's and the train's scale decide, in one place.
* :mod:`~rail_ocp.ocp.problem`: a train's optimal-control problem as data (``TrainOcp``).
* :mod:`~rail_ocp.ocp.transcription`: Radau collocation of a declared problem, the one ``nlpsol``.
* :mod:`~rail_ocp.ocp.windows`: overlapping windows on a fixed schedule, and the two-process split.
* :mod:`~rail_ocp.ocp.roundtrip`: the optimal controls re-simulated.
* :mod:`~rail_ocp.ocp.inverse`: the exact inverse, a tracking problem declared on the layer.
* :mod:`~rail_ocp.ocp.compare`: feedback IS beside the exact inverse, and the gain sweep.
"""
