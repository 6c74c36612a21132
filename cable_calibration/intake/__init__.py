"""Messages into the loop: the router the node and replay share (decoded messages to the
calibrator, by topic and joint name) and offline replay (a bag through it). Above ``io``
(it reads bags and builds the loop from the settings), below ``report`` and ``ros``; imports
:mod:`msg_adapters`, never rclpy."""
