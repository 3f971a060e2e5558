// A Foxglove WebSocket client built from the code Foxglove itself uses: @foxglove/ws-protocol's
// FoxgloveClient, @foxglove/rosmsg to parse a channel's ros2msg schema and
// @foxglove/rosmsg2-serialization to decode its CDR messages (what Foxglove and Lichtblick do
// with foxglove_bridge's channels).
//
//   node client.mjs URL COUNT TIMEOUT_S TOPIC [TOPIC ...]
//   node client.mjs URL for:SECONDS TIMEOUT_S TOPIC [TOPIC ...]   (bench: count, decode all)
//
// Prints one JSON object per line: {"channels": [{topic, encoding, schemaName, schemaEncoding}]}
// once the server has advertised every TOPIC, then {"topic", "logTime", "message"} for the first
// COUNT messages of each TOPIC, then {"done": true}. Exits 1 on a timeout or an error (the
// reason on stderr), 0 otherwise.
// (CommonJS packages: their default export holds the named ones)
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const [url, countArg, timeoutArg, ...topics] = process.argv.slice(2);
const countFor = countArg?.startsWith("for:") ? Number(countArg.slice(4)) : null;
const count = countFor === null ? Number(countArg) : Infinity;
const timeoutMs = Number(timeoutArg) * 1000;
if (!url || !(count > 0) || !(timeoutMs > 0) || topics.length === 0) {
  console.error("usage: node client.mjs URL COUNT TIMEOUT_S TOPIC [TOPIC ...]");
  process.exit(2);
}

const out = (obj) => process.stdout.write(JSON.stringify(obj, (_k, v) =>
  (typeof v === "bigint" ? Number(v) : ArrayBuffer.isView(v) ? Array.from(v) : v)) + "\n");

// The foxglove-sdk server (as foxglove_bridge >= 3) names its subprotocol "foxglove.sdk.v1", the
// same protocol as ws-protocol's "foxglove.websocket.v1" under a new name; Foxglove and
// Lichtblick offer both, and ws-protocol >= 0.7.5 leaves the choice to the WebSocket.
const client = new FoxgloveClient({
  ws: new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]),
});
const channels = new Map(); // id -> channel
const readers = new Map(); // subscription id -> {topic, reader}
const received = new Map(topics.map((t) => [t, 0]));
let subscribed = false;

const timer = setTimeout(() => {
  console.error(`timeout after ${timeoutArg} s; advertised: ` +
    JSON.stringify([...channels.values()].map((c) => c.topic)) +
    `; received: ${JSON.stringify(Object.fromEntries(received))}`);
  process.exit(1);
}, timeoutMs);

client.on("error", (err) => {
  console.error(`client error: ${err?.message ?? err}`);
  process.exit(1);
});

client.on("advertise", (newChannels) => {
  for (const ch of newChannels) channels.set(ch.id, ch);
  if (subscribed) return;
  const byTopic = new Map([...channels.values()].map((c) => [c.topic, c]));
  if (!topics.every((t) => byTopic.has(t))) return;
  subscribed = true;
  out({
    channels: [...channels.values()].map((c) => ({
      topic: c.topic, encoding: c.encoding, schemaName: c.schemaName,
      schemaEncoding: c.schemaEncoding,
    })),
  });
  for (const t of topics) {
    const ch = byTopic.get(t);
    if (ch.schemaEncoding !== "ros2msg" || ch.encoding !== "cdr") {
      console.error(`${t}: schema ${ch.schemaEncoding}, encoding ${ch.encoding} ` +
        "(expected ros2msg, cdr)");
      process.exit(1);
    }
    const reader = new MessageReader(parse(ch.schema, { ros2: true }));
    readers.set(client.subscribe(ch.id), { topic: t, reader });
  }
  if (countFor !== null) {
    const t0 = Date.now();
    const start = new Map(received);
    setTimeout(() => {
      const s = (Date.now() - t0) / 1000;
      out({ seconds: s, received: Object.fromEntries([...received].map(
        ([t, n]) => [t, n - start.get(t)])) });
      clearTimeout(timer);
      client.close();
      process.exit(0);
    }, countFor * 1000);
  }
});

client.on("message", ({ subscriptionId, timestamp, data }) => {
  const sub = readers.get(subscriptionId);
  if (!sub || received.get(sub.topic) >= count) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  const message = sub.reader.readMessage(bytes);
  if (countFor === null) out({ topic: sub.topic, logTime: timestamp, message });
  received.set(sub.topic, received.get(sub.topic) + 1);
  if ([...received.values()].every((n) => n >= count)) {
    out({ done: true });
    clearTimeout(timer);
    client.close();
    process.exit(0);
  }
});
