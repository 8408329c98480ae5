// An independent Foxglove WebSocket client for the tests: @foxglove/ws-protocol over the `ws`
// package (Node 20 has no global WebSocket), subprotocol foxglove.sdk.v1 (the only one the
// foxglove-sdk server speaks). It subscribes to the named topics as soon as they are advertised,
// decodes every message with the schema the server advertised (protobuf: a FileDescriptorSet,
// decoded with protobufjs; json: JSON.parse) and prints one JSON line per event on stdout:
//
//   {"event":"open"}
//   {"event":"advertise","channels":[{"id","topic","encoding","schemaName","schemaEncoding"}]}
//   {"event":"subscribed","topic":...}
//   {"event":"message","topic":...,"schemaName":...,"logTime":ns,"data":{...decoded...}}
//   {"event":"error","message":...}   {"event":"close","code":...}
//
// Usage: node foxglove_client.mjs ws://127.0.0.1:PORT /holograms,/scene [timeout_s]
// It exits when the connection closes, when stdin closes (the test is done) or after timeout_s.

import process from "node:process";
import wsProtocol from "@foxglove/ws-protocol"; // CommonJS: no named exports in Node

import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";
import WebSocket from "ws";

const [url, topicList = "", timeoutArg = "60"] = process.argv.slice(2);
if (!url) {
  process.stderr.write("usage: foxglove_client.mjs URL TOPIC[,TOPIC...] [timeout_s]\n");
  process.exit(2);
}
const wanted = new Set(topicList.split(",").filter(Boolean));
const { FoxgloveClient } = wsProtocol;
const SUBPROTOCOL = "foxglove.sdk.v1";

const emit = (obj) => process.stdout.write(JSON.stringify(obj) + "\n");

function decoderFor(channel) {
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (bytes) => JSON.parse(text.decode(bytes));
  }
  if (channel.encoding === "protobuf" && channel.schemaEncoding === "protobuf") {
    const set = descriptor.FileDescriptorSet.decode(Buffer.from(channel.schema, "base64"));
    const root = protobuf.Root.fromDescriptor(set, { keepCase: true });
    const type = root.lookupType(channel.schemaName);
    return (bytes) =>
      type.toObject(type.decode(bytes), { longs: Number, enums: String, defaults: true, arrays: true });
  }
  throw new Error(`cannot decode ${channel.topic}: ${channel.encoding}/${channel.schemaEncoding}`);
}

const ws = new WebSocket(url, [SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const bySubscription = new Map(); // subscription id -> { topic, schemaName, decode }

client.on("open", () => emit({ event: "open", protocol: ws.protocol }));
client.on("error", (err) => emit({ event: "error", message: String(err?.message ?? err) }));
client.on("advertise", (channels) => {
  emit({
    event: "advertise",
    channels: channels.map(({ id, topic, encoding, schemaName, schemaEncoding }) => ({
      id, topic, encoding, schemaName, schemaEncoding,
    })),
  });
  for (const channel of channels) {
    if (!wanted.has(channel.topic)) continue;
    let decode;
    try {
      decode = decoderFor(channel);
    } catch (err) {
      emit({ event: "error", message: String(err.message) });
      continue;
    }
    const id = client.subscribe(channel.id);
    bySubscription.set(id, { topic: channel.topic, schemaName: channel.schemaName, decode });
    emit({ event: "subscribed", topic: channel.topic });
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const sub = bySubscription.get(subscriptionId);
  if (!sub) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  try {
    emit({ event: "message", topic: sub.topic, schemaName: sub.schemaName, logTime: Number(timestamp),
           data: sub.decode(bytes) });
  } catch (err) {
    emit({ event: "error", message: `decode ${sub.topic}: ${err.message}` });
  }
});

let exitCode = 0;
function finish(code) {
  // a closing handshake, then exit on "close" (or after 2 s if the server does not answer)
  exitCode = code;
  try { client.close(); } catch { /* not open */ }
  setTimeout(() => process.exit(exitCode), 2000).unref();
}
client.on("close", (event) => {
  emit({ event: "close", code: event?.code ?? null });
  process.exit(exitCode);
});
process.stdin.on("end", () => finish(0));
process.stdin.on("error", () => finish(0));
process.stdin.resume();
setTimeout(() => {
  emit({ event: "timeout" });
  finish(1);
}, Number(timeoutArg) * 1000).unref();
