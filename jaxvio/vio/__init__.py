"""The sliding-window VIO problem and estimator (the vio layer): the window's
variables and factor groups (:mod:`.problem`), its checks and builder, the
marginalization, observability, batched solves, bundle adjustment in the large
(:mod:`.bal`), the estimator package and initialization.
"""
