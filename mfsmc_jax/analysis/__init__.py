"""What a flight's numbers mean: ``stability`` (the classes and the one group rule, from metrics,
no JAX) and ``linear`` (the loop's own linear stability: Jacobian of one sensor period).
"""
