// A Foxglove WebSocket client the project did not write (@foxglove/ws-protocol's FoxgloveClient),
// decoding with @foxglove/rosmsg + @foxglove/rosmsg2-serialization, for test/test_foxglove_live.py.
//
// node live_client.js URL SECONDS K1 UNSTABLE_K1 OUT_JSON
// Connects (retrying until the server is up), subscribes to /wip/true_state, /wip/markers,
// /wip/markers/wheel_frame, /diagnostics and the layout's other plotted topics (/wip/estimate,
// /wip/effort_controller/commands), decodes every message; once the state has
// arrived for 3 s it sets /wip_pid.k1 to K1, then to UNSTABLE_K1 (both as JavaScript numbers),
// then opens a second, raw connection that subscribes to every channel, sends garbage and
// vanishes in the middle of a frame. It ends when the server closes or SECONDS pass, and writes
// OUT_JSON: what it received and decoded (stamps as [sec, nanosec]: a JavaScript number holds
// no nanosecond stamp exactly), the parameter replies and the status messages.
"use strict";
const fs = require("fs");
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

const [url, seconds, k1, unstableK1, outPath] = [process.argv[2], Number(process.argv[3]),
  Number(process.argv[4]), Number(process.argv[5]), process.argv[6]];
const WANTED = ["/wip/true_state", "/wip/markers", "/wip/markers/wheel_frame", "/diagnostics",
  "/wip/estimate", "/wip/effort_controller/commands"];
const PROTOCOLS = [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"];
const out = { connected: false, channels: {}, received: {}, first_ns: {}, last_ns: {},
  true_state: [], markers: [], wheel_frame: [], diagnostics: [], lengths: {}, params: {},
  status: [],
  errors: [], vanished: false, subscribed: [], unadvertised: [] };
const started = Date.now();
let client = null;
let subs = {};
let stage = 0;
let stateSince = null;

function finish(why) {
  out.ended = why;
  fs.writeFileSync(outPath, JSON.stringify(out));
  process.exit(0);
}
setTimeout(() => finish("timeout"), seconds * 1000);

function decodeStamp(h) { return [h.stamp.sec, h.stamp.nanosec]; }

function onMessage(m) {
  const s = subs[m.subscriptionId];
  if (!s) return;
  const now = Number(process.hrtime.bigint());
  out.received[s.topic] = (out.received[s.topic] || 0) + 1;
  if (!(s.topic in out.first_ns)) out.first_ns[s.topic] = now;
  out.last_ns[s.topic] = now;
  let msg;
  try {
    msg = s.reader.readMessage(new Uint8Array(m.data.buffer, m.data.byteOffset, m.data.byteLength));
  } catch (e) {
    out.errors.push(`${s.topic}: decode: ${e.message}`);
    return;
  }
  if (s.topic === "/wip/true_state") {
    out.true_state.push([decodeStamp(msg.header), msg.name, Array.from(msg.position)]);
    if (stateSince === null) stateSince = Date.now();
  } else if (s.topic === "/wip/markers") {
    const w = msg.markers[0];
    out.markers.push([decodeStamp(w.header), msg.markers.length, w.header.frame_id,
      w.pose.position.x, w.pose.position.z, msg.markers[5].text]);
  } else if (s.topic === "/wip/markers/wheel_frame") {
    out.wheel_frame.push([decodeStamp(msg.header), msg.header.frame_id, msg.child_frame_id,
      msg.transform.translation.x]);
  } else if (s.topic === "/diagnostics") {
    for (const st of msg.status) out.diagnostics.push([st.name, st.level, st.message]);
  } else {          // what the layout's plots index: /wip/estimate.position, commands.data
    out.lengths[s.topic] = (msg.position || msg.data).length;
  }
}

// A second client that subscribes to everything, sends garbage, then vanishes mid-frame.
function vanishingClient(channels) {
  const ws = new WebSocket(url, PROTOCOLS);
  ws.on("error", (e) => out.errors.push(`vanishing client: ${e.message}`));
  ws.on("message", (data, isBinary) => {
    if (isBinary) return;
    const msg = JSON.parse(data.toString());
    if (msg.op !== "advertise") return;
    ws.send(JSON.stringify({ op: "subscribe", subscriptions: msg.channels.map((c, i) =>
      ({ id: 1000 + i, channelId: c.id })) }));
    ws.send("{this is not json");
    ws.send(Buffer.from([0xff, 0x00, 0x13]));
    setTimeout(() => {
      // A masked text frame header announcing 4096 bytes, then 3 of them, then gone.
      ws._socket.write(Buffer.from([0x81, 0xfe, 0x10, 0x00, 1, 2, 3, 4, 0x41, 0x42, 0x43]));
      ws._socket.destroy();
      out.vanished = true;
    }, 1000);
  });
}

function tick() {
  if (stage === 0 && stateSince !== null && Date.now() - stateSince > 3000) {
    stage = 1;
    client.setParameters([{ name: "/wip_pid.k1", value: k1 }], "set-stable");
  } else if (stage === 2) {
    stage = 3;
    client.setParameters([{ name: "/wip_pid.k1", value: unstableK1 }], "set-unstable");
  } else if (stage === 4) {
    stage = 5;
    client.getParameters(["/wip_pid.k1", "/wip_pid.k2"], "get-after");
  } else if (stage === 6) {
    stage = 7;
    vanishingClient();
  }
}

function connect() {
  const ws = new WebSocket(url, PROTOCOLS);
  ws.on("error", () => {});
  ws.on("unexpected-response", () => {});
  ws.on("close", () => {
    if (out.connected) finish("server closed");
    else setTimeout(connect, 300);
  });
  ws.on("open", () => {
    out.connected = true;
    out.protocol = ws.protocol;
    out.connect_s = (Date.now() - started) / 1000;
    client = new FoxgloveClient({ ws });
    client.on("serverInfo", (i) => { out.server = { name: i.name, capabilities: i.capabilities }; });
    client.on("status", (s) => out.status.push([s.level, s.message]));
    client.on("unadvertise", (ids) => out.unadvertised.push(ids));
    client.on("advertise", (channels) => {
      for (const ch of channels) {
        out.channels[ch.topic] = [ch.schemaName, ch.encoding, ch.schemaEncoding];
        if (!WANTED.includes(ch.topic)) continue;
        try {
          const reader = new MessageReader(parse(ch.schema, { ros2: true }));
          subs[client.subscribe(ch.id)] = { topic: ch.topic, reader };
          out.subscribed.push([ch.topic, ch.id, (Date.now() - started) / 1000]);
        } catch (e) {
          out.errors.push(`${ch.topic}: subscribe: ${e.message}`);
        }
      }
    });
    client.on("message", onMessage);
    client.on("parameterValues", (p) => {
      out.params[p.id || "update"] = p.parameters.map((q) => [q.name, q.type, q.value]);
      if (p.id === "set-stable") stage = 2;
      if (p.id === "set-unstable") stage = 4;
      if (p.id === "get-after") stage = 6;
    });
    setInterval(tick, 100);
  });
}
connect();
