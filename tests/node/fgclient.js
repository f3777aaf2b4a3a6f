// Foxglove's own WebSocket client library (@foxglove/ws-protocol, npm) against our live server,
// for tests/test_foxglove.py::test_live_with_foxglove_ws_protocol (skipped where Node.js or the
// library is missing). Usage: node fgclient.js ws://127.0.0.1:PORT SECONDS
// The library's client speaks "foxglove.websocket.v1"; the official SDK's server (0.30) speaks
// "foxglove.sdk.v1" only, so the socket offers that first (the frames are the same).
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const url = process.argv[2];
const seconds = Number(process.argv[3] || 5);
const out = { server: null, channels: {}, counts: {} };
const subs = {};
const done = () => { console.log(JSON.stringify(out)); process.exit(0); };

function connect(deadline) {
  const ws = new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  ws.on("error", () => {
    if (Date.now() < deadline) setTimeout(() => connect(deadline), 50);
    else { out.error = "could not connect"; done(); }
  });
  ws.on("open", () => {
    const client = new FoxgloveClient({ ws });
    client.on("serverInfo", (info) => { out.server = info.name; });
    client.on("advertise", (channels) => {
      for (const ch of channels) {
        out.channels[ch.topic] = { schemaName: ch.schemaName, encoding: ch.encoding };
        subs[client.subscribe(ch.id)] = ch.topic;
      }
    });
    client.on("message", ({ subscriptionId }) => {
      const topic = subs[subscriptionId];
      out.counts[topic] = (out.counts[topic] || 0) + 1;
    });
    client.on("close", done);
    setTimeout(done, seconds * 1000);
  });
}
connect(Date.now() + 20000);
