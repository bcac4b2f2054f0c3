"""Check that the services the tests use answer on loopback; start one that is down (CI runs as root
on a machine whose services were started before the session). Plain sockets: no venv needed."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

SERVICES = {
    "postgresql": (5432, "pg_ctlcluster --skip-systemctl-redirect $(ls /etc/postgresql) main start"),
    "redis": (
        6379,
        "redis-server --daemonize yes --bind 127.0.0.1 -::1 --port 6379 --save '' --appendonly no",
    ),
    "mosquitto": (1883, "mosquitto -d -c /etc/mosquitto/mosquitto.conf"),
    "nats": (
        4222,
        "start-stop-daemon --start --oknodo --background --exec /usr/sbin/nats-server -- -a 127.0.0.1 -p 4222 -js",
    ),
}


def answers(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=2):
            return True
    except OSError:
        return False


def main() -> int:
    failed = []
    for name, (port, start) in SERVICES.items():
        if not answers(port):
            print(f"{name}: not answering on {port}; starting it")
            subprocess.run(start, shell=True, check=False)
            for _ in range(20):
                if answers(port):
                    break
                time.sleep(0.5)
        ok = answers(port)
        print(f"{name}: {'ok' if ok else 'DOWN'} (127.0.0.1:{port})")
        if not ok:
            failed.append(name)
    if "postgresql" not in failed:
        out = subprocess.run(
            ["psql", "-h", "127.0.0.1", "-U", "postgres", "-d", "test", "-tAc", "select 1"],
            capture_output=True,
            text=True,
            check=False,
        )
        print(f"postgresql query: {out.stdout.strip() or out.stderr.strip()}")
        if out.stdout.strip() != "1":
            failed.append("postgresql-query")
    if failed:
        print(f"services down: {failed}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
