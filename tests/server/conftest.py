"""Server tests: the helpers (a real app on 127.0.0.1, a real aiortc peer) live in server_testkit.py."""
