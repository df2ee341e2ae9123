#!/usr/bin/env python3
"""A stalled viewer of armrt's live view, for tests and benchmarks: it subscribes to every channel over the
Foxglove WebSocket protocol, then reads nothing for a while, with a small socket receive buffer so that the
kernel cannot hold the backlog for it (Node's `ws` cannot set one). Then it reads what still comes.

    stalled_client.py ws://127.0.0.1:8765 STALL_S

Prints {"event": "stalled", "channels": n} once subscribed and, at the end (2 s after the stall, or when
the server closes), {"event": "resumed", "received": {topic: [count, first log time, last log time]}}.
"""
import base64
import json
import os
import socket
import struct
import sys
import time

RECEIVE_BUFFER = 8192


def read_exact(sock, n):
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise EOFError
        data += chunk
    return data


def read_frame(sock):
    """(opcode, payload) of one unmasked server frame."""
    b0, b1 = read_exact(sock, 2)
    length = b1 & 0x7F
    if length == 126:
        (length,) = struct.unpack(">H", read_exact(sock, 2))
    elif length == 127:
        (length,) = struct.unpack(">Q", read_exact(sock, 8))
    return b0 & 0x0F, read_exact(sock, length)


def send_text(sock, text):
    payload = text.encode()
    mask = os.urandom(4)
    header = bytes([0x81])
    if len(payload) < 126:
        header += bytes([0x80 | len(payload)])
    else:
        header += bytes([0x80 | 126]) + struct.pack(">H", len(payload))
    masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    sock.sendall(header + mask + masked)


def main(url, stall_s):
    host, port = url.removeprefix("ws://").rstrip("/").rsplit(":", 1)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
    sock.connect((host, int(port)))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
        ).encode()
    )
    response = b""
    while b"\r\n\r\n" not in response:
        response += read_exact(sock, 1)
    if b" 101 " not in response.split(b"\r\n")[0]:
        print(f"stalled_client.py: handshake refused: {response!r}", file=sys.stderr)
        return 1
    topics = {}
    # serverInfo, then the advertisement of every channel.
    while not topics:
        opcode, payload = read_frame(sock)
        if opcode == 1:
            message = json.loads(payload)
            if message.get("op") == "advertise":
                topics = {c["id"]: c["topic"] for c in message["channels"]}
    subscriptions = [{"id": i, "channelId": cid} for i, cid in enumerate(topics)]
    send_text(sock, json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
    by_subscription = {s["id"]: topics[s["channelId"]] for s in subscriptions}
    print(json.dumps({"event": "stalled", "channels": len(subscriptions)}), flush=True)
    time.sleep(stall_s)
    received = {}
    sock.settimeout(2.0)
    until = time.monotonic() + 2.0
    try:
        while time.monotonic() < until:
            opcode, payload = read_frame(sock)
            if opcode == 8:
                break
            # Binary message data: opcode 1, subscription id (u32), log time (u64), the message.
            if opcode == 2 and payload[0] == 1:
                sub, log_time = struct.unpack_from("<IQ", payload, 1)
                topic = by_subscription.get(sub)
                count, first, _ = received.get(topic, (0, log_time, log_time))
                received[topic] = (count + 1, first, log_time)
    except (EOFError, OSError):
        pass
    print(json.dumps({"event": "resumed", "received": received}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], float(sys.argv[2])))
