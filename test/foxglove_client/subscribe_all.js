// Subscribes to every channel the server advertises and counts what arrives (bench_foxglove.py).
// node subscribe_all.js URL SECONDS OUT_JSON [REGEX]: retries until the server is up; writes
// OUT_JSON when the server closes or SECONDS pass. With REGEX, only the channels it matches.
"use strict";
const fs = require("fs");
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");

const [url, seconds, outPath] = [process.argv[2], Number(process.argv[3]), process.argv[4]];
const only = new RegExp(process.argv[5] || ".");
const out = { connected: false, received: {}, bytes: 0 };
const topics = {};
function finish(why) {
  out.ended = why;
  fs.writeFileSync(outPath, JSON.stringify(out));
  process.exit(0);
}
setTimeout(() => finish("timeout"), seconds * 1000);

function connect() {
  const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
  ws.on("error", () => {});
  ws.on("close", () => (out.connected ? finish("server closed") : setTimeout(connect, 300)));
  ws.on("open", () => {
    out.connected = true;
    const client = new FoxgloveClient({ ws });
    client.on("advertise", (channels) => {
      for (const ch of channels) {
        if (only.test(ch.topic)) topics[client.subscribe(ch.id)] = ch.topic;
      }
    });
    client.on("message", (m) => {
      const t = topics[m.subscriptionId];
      out.received[t] = (out.received[t] || 0) + 1;
      out.bytes += m.data.byteLength;
    });
  });
}
connect();
