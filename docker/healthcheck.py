"""Docker HEALTHCHECK for the vvcast image: GET /healthz on the server in this container.

Exit 0 when it answers 200, 1 otherwise (Docker's contract). Asks the URL the entrypoint wrote (https when it
set up TLS), without verifying the self-signed certificate: this only asks our own process on 127.0.0.1
whether it is up. Standard library only, so it runs with the image's python3.
"""

from __future__ import annotations

import os
import ssl
import sys
import urllib.error
import urllib.request

URL_FILE = "/tmp/vvcast-healthz-url"


def main() -> int:
    try:  # written by the entrypoint just before it starts the server
        url = open(URL_FILE, encoding="utf-8").read().strip()
    except OSError:
        scheme = "http" if os.environ.get("VVCAST_TLS", "auto") == "off" else "https"
        url = f"{scheme}://127.0.0.1:{os.environ.get('VVCAST_PORT', '8443')}/healthz"
    # our own self-signed certificate: nothing to verify it against
    context = ssl._create_unverified_context() if url.startswith("https:") else None
    try:
        with urllib.request.urlopen(url, timeout=4, context=context) as response:
            ok = response.status == 200
            print(f"{url}: {response.status}")
            return 0 if ok else 1
    except (urllib.error.URLError, OSError) as exc:
        print(f"{url}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
