"""The rclpy side of the graph: the base nodes and their entry point (`node`: a node asks for
``self.publisher(topic)`` / ``self.subscription(topic, callback)`` and gets the type and QoS of
the graph's table), `map_node` (the DD-map consumers), rclpy's QoS profiles built from the
graph's data (`qos`), parameter descriptors (`params`), the typed messages the nodes publish
(`convert`), the heartbeats of long work (`activity`), both sides of the ready handshake against
the live graph (`matching`) and looking at a running graph (`introspection`).

Everything that needs no rclpy lives below: the graph's description, building and running
(`maisac_ros.graph`), the messages on the wire (`maisac_ros.wire`).
"""
