"""Stand-in of nav2_msgs/action/NavigateToPose (Humble's fields)."""

from geometry_msgs.msg import PoseStamped


class NavigateToPose:
    class Goal:
        def __init__(self, pose=None, behavior_tree=""):
            self.pose, self.behavior_tree = pose or PoseStamped(), behavior_tree

    class Result:
        pass

    class Feedback:
        def __init__(self):
            self.current_pose, self.navigation_time, self.estimated_time_remaining = PoseStamped(), None, None
            self.number_of_recoveries, self.distance_remaining = 0, 0.0
