"""Stage 5, optimal control: the collocation NLP solved with Ipopt, and its comparison with feedback IS.

* :mod:`~rail_ocp.ocp.inverse`: the exact inverse (tracking) problem.
* :mod:`~rail_ocp.ocp.compare`: feedback IS beside the exact inverse, and the gain sweep.
"""
