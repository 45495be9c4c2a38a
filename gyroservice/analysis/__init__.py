"""Analysis tools, apart from the daemon's core: benchmarks (:mod:`.bench`), IMU
characterisation from a still log (:mod:`.characterize`, the ``characterize`` command in
:mod:`gyroservice.cli.characterize`) and the end-to-end demo without hardware (:mod:`.demo`).

Plots and progress bars need the ``[analysis]`` extra (``pip install gyroservice[analysis]``).
"""
