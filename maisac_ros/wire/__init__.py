"""Messages on the wire, without rclpy: the .msg definitions (`definitions`), the byte layouts
compiled from them (`layout`), any message's CDR (`cdr`; `tree_writer`: by walking the definitions, for
messages of many nested messages), the per-message fast path the nodes
use (`messages`), the one set of rules a received value is checked by (`values`), and any
message of any schema through mcap-ros2-support (`dynamic`: bags, the live rerun view), old bags'
messages re-encoded for today's definitions (`reencode`)."""
