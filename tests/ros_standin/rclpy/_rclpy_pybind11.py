"""Stand-in of the exception type rclpy's C extension raises for rcl failures."""


class RCLError(RuntimeError):
    pass
