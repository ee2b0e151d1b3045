"""Stand-in of rclpy.task.Future."""


class Future:
    def __init__(self, *, executor=None):
        self._done, self._result, self._cancelled, self._callbacks = False, None, False, []

    def done(self):
        return self._done

    def cancelled(self):
        return self._cancelled

    def cancel(self):
        if not self._done:
            self._done, self._cancelled = True, True

    def result(self):
        return self._result

    def set_result(self, result):
        self._result, self._done = result, True
        for callback in self._callbacks:
            callback(self)

    def add_done_callback(self, callback):
        if self._done:
            callback(self)
        else:
            self._callbacks.append(callback)
