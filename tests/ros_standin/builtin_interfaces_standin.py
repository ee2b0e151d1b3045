"""builtin_interfaces/Time, as the stand-in's clock stamps messages."""


class Time:
    def __init__(self, sec=0, nanosec=0):
        self.sec, self.nanosec = sec, nanosec
