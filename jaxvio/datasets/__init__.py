"""Reference datasets bundled with (or read by) jaxvio.

Submodules are imported on demand, so importing this package costs nothing::

    from jaxvio.datasets import nist
    problem = nist.load("Misra1a")
"""
