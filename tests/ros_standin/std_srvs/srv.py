"""Stand-in of std_srvs/srv/Empty."""


class Empty:
    class Request:
        pass

    class Response:
        pass
