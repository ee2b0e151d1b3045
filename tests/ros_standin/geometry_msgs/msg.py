"""Stand-in of the geometry_msgs messages the runner builds and reads (fields as the .msg files define them)."""


class _Msg:
    __slots__ = ()

    def __setattr__(self, name, value):
        if name not in self.__slots__:
            raise AttributeError(f"{type(self).__name__} has no field {name!r}")
        object.__setattr__(self, name, value)


class Point(_Msg):
    __slots__ = ("x", "y", "z")

    def __init__(self, x=0.0, y=0.0, z=0.0):
        self.x, self.y, self.z = x, y, z


class Quaternion(_Msg):
    __slots__ = ("w", "x", "y", "z")

    def __init__(self, x=0.0, y=0.0, z=0.0, w=1.0):
        self.x, self.y, self.z, self.w = x, y, z, w


class Pose(_Msg):
    __slots__ = ("orientation", "position")

    def __init__(self, position=None, orientation=None):
        self.position, self.orientation = position or Point(), orientation or Quaternion()


class Header(_Msg):
    __slots__ = ("frame_id", "stamp")

    def __init__(self, stamp=None, frame_id=""):
        from builtin_interfaces_standin import Time
        self.stamp, self.frame_id = stamp or Time(), frame_id


class PoseStamped(_Msg):
    __slots__ = ("header", "pose")

    def __init__(self, header=None, pose=None):
        self.header, self.pose = header or Header(), pose or Pose()


class PoseWithCovariance(_Msg):
    __slots__ = ("covariance", "pose")

    def __init__(self, pose=None, covariance=None):
        self.pose, self.covariance = pose or Pose(), covariance if covariance is not None else [0.0] * 36


class PoseWithCovarianceStamped(_Msg):
    __slots__ = ("header", "pose")

    def __init__(self, header=None, pose=None):
        self.header, self.pose = header or Header(), pose or PoseWithCovariance()
