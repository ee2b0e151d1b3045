"""Stand-in of lifecycle_msgs/srv/GetState."""


class _State:
    def __init__(self, id=0, label=""):
        self.id, self.label = id, label


class GetState:
    class Request:
        pass

    class Response:
        def __init__(self, current_state=None):
            self.current_state = current_state or _State()
