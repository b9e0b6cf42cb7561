"""Realisations of the model: one CPI split as the ROS graph splits it, and the Monte-Carlo evaluation."""
