"""soft_ilc_ros: decentralized iterative learning control for qbmove soft robots.

Pure layers (no ROS import): :mod:`soft_ilc_ros.model`, :mod:`soft_ilc_ros.ilc`,
:mod:`soft_ilc_ros.sim`, :mod:`soft_ilc_ros.qbmove`, :mod:`soft_ilc_ros.driver`,
:mod:`soft_ilc_ros.recording`, :mod:`soft_ilc_ros.experiment`.  ROS 2 adapters live in
:mod:`soft_ilc_ros.nodes`.
"""
__version__ = '0.1.0'
