"""What makes the MPC safe (DESIGN §6): the exact check of every answer (``plan_check``), the
fallback and the bounded position hold (``fallback``, ``hold``, ``hold_guarantee``), the
certificate of corridor regions (``region_certificate``) and the independent clearance check
of an executed trajectory (``verification``, ``clearance_bounds``).
"""
