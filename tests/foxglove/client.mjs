// Foxglove's own protocol client (@foxglove/ws-protocol) on a `ugrasp view` server, as the
// Foxglove app connects: `node client.mjs URL TOPIC[,TOPIC…] TIMEOUT_MS`. Subscribes to each
// named topic once it is advertised and prints, as one JSON object, the server's name, every
// advertised channel and, per named topic, the first message's size and first bytes. Exits 1
// when a named topic is not advertised or sends nothing in time.
import protocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = protocol;

const [url, wanted, timeoutMs] = process.argv.slice(2);
const topics = wanted.split(",");
// The Foxglove SDK's servers speak the protocol's v1 as `foxglove.sdk.v1`; this client's own
// name for it is `foxglove.websocket.v1`. Offer both, as the Foxglove app does.
const client = new FoxgloveClient({
  ws: new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]),
});
const result = { server: null, channels: [], received: {} };
const subscriptions = new Map();

function finish(code) {
  console.log(JSON.stringify(result));
  client.close();
  process.exit(code);
}

client.on("serverInfo", (info) => {
  result.server = info.name;
});
client.on("advertise", (channels) => {
  for (const c of channels) {
    result.channels.push({
      topic: c.topic,
      encoding: c.encoding,
      schemaName: c.schemaName,
      schemaEncoding: c.schemaEncoding,
      schema: c.schema,
    });
    if (topics.includes(c.topic) && ![...subscriptions.values()].includes(c.topic)) {
      subscriptions.set(client.subscribe(c.id), c.topic);
    }
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = subscriptions.get(subscriptionId);
  if (topic && !(topic in result.received)) {
    const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
    result.received[topic] = { length: bytes.length, head: Array.from(bytes.slice(0, 4)) };
    if (topics.every((t) => t in result.received)) {
      finish(0);
    }
  }
});
client.on("error", (e) => {
  result.error = String(e);
});
setTimeout(() => finish(1), Number(timeoutMs));
