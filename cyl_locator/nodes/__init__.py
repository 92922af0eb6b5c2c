"""ROS 2 glue: nodes that convert messages, hold parameters and call the core packages.

Like every process of the package, the nodes use one BLAS thread unless the user chose otherwise (set in
``cyl_locator/__init__.py``, before NumPy is first imported).
"""
