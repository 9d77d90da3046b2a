"""Pure numerical core of tsmc_ros (numpy/scipy only; never imports rclpy or message packages).

Modules: :mod:`manifold` (sliding manifolds, eq. 9-16), :mod:`rbf` (RBF network, eq. 1-2 and 22),
:mod:`filters` (velocity estimation), :mod:`controllers` (TSMC eq. 21, LSMC, PD and the control
loop), :mod:`trajectory` (references and interpolation), :mod:`metrics` (Section IV-B indices).
"""
