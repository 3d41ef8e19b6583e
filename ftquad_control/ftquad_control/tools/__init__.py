"""Command-line tools and what they report: ``ftquad_run`` (the ROS system), ``ftquad_headless``,
``ftquad_sweep``, ``ftquad_analyze``, the demo, metrics and figures.
"""
