"""``vvcast serve --processes N``: one box, several render processes behind one port. The process the user starts
is the front (front.py): it checks the token and Origin, serves the web client, /readyz, /healthz and /metrics for
the whole box, starts and restarts the workers (pool.py: each a ``vvcast serve --processes 1`` on 127.0.0.1), puts
each new session on the least-loaded worker with room (placement.py) and relays its WebSocket there (relay.py).
WebRTC media goes straight between the client and the worker."""
