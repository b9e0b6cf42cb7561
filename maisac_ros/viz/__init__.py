"""Pictures: static matplotlib figures (`figures`, `curves`), rerun recordings (`rerun`), the maps'
one colour scale (`colour_scale`), the run in standard ROS message types for RViz, Foxglove and
PlotJuggler (`standard_topics`: the messages; `standard_feed`: what the viz node sends per CPI),
and the Foxglove live view's channels and layout (`foxglove`)."""
