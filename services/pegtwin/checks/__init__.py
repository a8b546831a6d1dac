"""Independent fidelity checks, judged from a service's output alone.

:mod:`.plan`: a plan against the game it should play (``pegtwin plan --check``).  :mod:`.poses`: a pose
stream against its scene, solution and Table I (``pegtwin check``).
"""
