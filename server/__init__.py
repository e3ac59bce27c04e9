"""vvcast's server side: the aiohttp app, sessions, renderer, streaming and the ``vvcast`` command line."""
