"""What a flight's numbers mean: ``stability`` (the classes and the majority rule, from metrics,
no JAX) and ``linear`` (the loop's own linear stability: Jacobian of one sensor period).
"""
