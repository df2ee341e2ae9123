// A third-party Foxglove WebSocket client for armrt's live view, for tests and benchmarks: Foxglove's own
// protocol client (@foxglove/ws-protocol) over `ws`, decoding with Foxglove's ROS 2 CDR reader.
//
//   node client.mjs --url ws://127.0.0.1:8765 [--topic /joint_state ...] [--count N]
//                   [--send '{"theta_d": [0.5, -0.3]}' ...] [--connect-after S] [--timeout S]
//                   [--burst N]
//
// Prints one JSON line per event on stdout: {"event": "message", "topic", "log_time", "msg"} for the
// first N messages of each --topic, {"event": "status", "level", "message"} for each status, and
// {"event": "sent", "payload"} for each --send. The --send payloads go out on /armrt/steer (JSON) once
// N messages of the first topic have arrived, each after the answer to the one before. With --burst N the
// first --send goes out N times at once, as soon as the server is there, and the client exits after N
// answers: a client that floods. (A stalled viewer
// is stalled_client.py: it needs a small socket buffer, which `ws` cannot set.)
// The packages are CommonJS: their exports come through the default import.
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const args = { topics: [], sends: [], count: 20, timeout: 30, url: "", connectAfter: 0, burst: 0 };
const argv = process.argv.slice(2);
for (let i = 0; i < argv.length; i++) {
  const key = argv[i];
  const value = () => argv[++i];
  if (key === "--url") args.url = value();
  else if (key === "--topic") args.topics.push(value());
  else if (key === "--count") args.count = Number(value());
  else if (key === "--send") args.sends.push(value());
  else if (key === "--timeout") args.timeout = Number(value());
  else if (key === "--connect-after") args.connectAfter = Number(value());
  else if (key === "--burst") args.burst = Number(value());
  else {
    console.error(`client.mjs: unknown option ${key}`);
    process.exit(2);
  }
}

const print = (event) =>
  process.stdout.write(
    JSON.stringify(event, (_k, v) => (typeof v === "bigint" ? v.toString() : v)) + "\n",
  );

if (args.connectAfter > 0) await new Promise((resolve) => setTimeout(resolve, args.connectAfter * 1000));
// The server accepts only the SDK's subprotocol.
const ws = new WebSocket(args.url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const bySubscription = new Map(); // subscription id → { topic, reader, seen }
const counts = new Map();
let steerChannel = null;
let pending = [...args.sends];
let awaitingAnswer = false;

setTimeout(() => {
  console.error("client.mjs: timed out");
  process.exit(3);
}, args.timeout * 1000).unref();

function sendNext() {
  if (awaitingAnswer) return;
  if (pending.length === 0) {
    if (args.sends.length > 0 || args.topics.every((t) => (counts.get(t) ?? 0) >= args.count)) {
      client.close();
      process.exit(0);
    }
    return;
  }
  if (steerChannel === null) {
    steerChannel = client.advertise({ topic: "/armrt/steer", encoding: "json", schemaName: "armrt/Steer" });
  }
  const payload = pending.shift();
  awaitingAnswer = true;
  print({ event: "sent", payload });
  client.sendMessage(steerChannel, new TextEncoder().encode(payload));
}

client.on("error", (e) => {
  console.error(`client.mjs: ${e?.message ?? e}`);
  process.exit(4);
});
client.on("close", (e) => {
  console.error(`client.mjs: connection closed (${e?.code ?? ""} ${e?.reason ?? ""})`);
  process.exit(5);
});
let burstAnswers = 0;
client.on("status", (s) => {
  print({ event: "status", level: s.level, message: s.message });
  if (args.burst > 0) {
    burstAnswers += 1;
    if (burstAnswers === args.burst) {
      client.close();
      process.exit(0);
    }
    return;
  }
  awaitingAnswer = false;
  sendNext();
});
client.on("serverInfo", () => {
  if (args.burst === 0) return;
  steerChannel = client.advertise({ topic: "/armrt/steer", encoding: "json", schemaName: "armrt/Steer" });
  const payload = new TextEncoder().encode(args.sends[0]);
  for (let i = 0; i < args.burst; i++) client.sendMessage(steerChannel, payload);
  print({ event: "sent", payload: args.sends[0], count: args.burst });
});
client.on("advertise", (channels) => {
  for (const channel of channels) {
    const wanted = args.topics.includes(channel.topic);
    if (!wanted) continue;
    const reader =
      channel.encoding === "cdr" && channel.schemaEncoding === "ros2msg"
        ? new MessageReader(parse(channel.schema, { ros2: true }))
        : null;
    const id = client.subscribe(channel.id);
    bySubscription.set(id, { topic: channel.topic, reader });
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const sub = bySubscription.get(subscriptionId);
  if (!sub) return;
  const seen = counts.get(sub.topic) ?? 0;
  if (seen >= args.count) return;
  counts.set(sub.topic, seen + 1);
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  print({ event: "message", topic: sub.topic, log_time: timestamp, msg: sub.reader ? sub.reader.readMessage(bytes) : null });
  const first = args.topics[0];
  if ((counts.get(first) ?? 0) >= args.count) sendNext();
});
