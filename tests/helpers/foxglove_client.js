// A Foxglove WebSocket client made of the official @foxglove/ws-protocol (npm), for the tests
// of the foxglove_bridge node (tests/ros/test_foxglove.py): it connects, lists the advertised
// channels, subscribes to all of them and writes what arrives as JSON lines.
//
//   node foxglove_client.js URL OUT.jsonl STOP_TOPIC STOP_COUNT TIMEOUT_S
//
// OUT.jsonl: {"channels": [...advertised channels...]} first, then one line per message
// {"topic", "channel", "timestamp" (ns, as a string), "data" (the payload, base64)}; it ends
// once STOP_COUNT messages of STOP_TOPIC have arrived (exit 0), or after TIMEOUT_S (exit 3), or
// when the connection fails or closes first (exit 4). NODE_PATH names where the packages are.
'use strict';
const fs = require('fs');
const { FoxgloveClient } = require('@foxglove/ws-protocol');
const WebSocket = require('ws');

const [url, outPath, stopTopic, stopCountText, timeoutText] = process.argv.slice(2);
const stopCount = Number(stopCountText);
const out = fs.openSync(outPath, 'w');
const write = (obj) => fs.writeSync(out, JSON.stringify(obj) + '\n');

// The client's own subprotocol name (foxglove.websocket.v1) and the one foxglove-sdk servers
// accept today (foxglove.sdk.v1: the same protocol, renamed); the server picks the one it speaks.
const client = new FoxgloveClient({
  ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, 'foxglove.sdk.v1']),
});
const channels = new Map(); // channel id -> channel
const bySubscription = new Map(); // subscription id -> channel
let seen = 0;
let done = false;

function finish(code) {
  if (done) return;
  done = true;
  fs.closeSync(out);
  try {
    client.close();
  } catch (e) {
    // already closed
  }
  process.exit(code);
}

client.on('advertise', (advertised) => {
  // the bridge advertises every channel at once when a client connects
  write({ channels: advertised });
  for (const channel of advertised) {
    channels.set(channel.id, channel);
    bySubscription.set(client.subscribe(channel.id), channel);
  }
});
client.on('message', ({ subscriptionId, timestamp, data }) => {
  const channel = bySubscription.get(subscriptionId);
  const bytes = Buffer.from(data.buffer, data.byteOffset, data.byteLength);
  write({ topic: channel.topic, channel: channel.id, timestamp: String(timestamp), data: bytes.toString('base64') });
  if (channel.topic === stopTopic && ++seen >= stopCount) finish(0);
});
client.on('error', (err) => {
  process.stderr.write(`foxglove_client: ${err && err.message ? err.message : err}\n`);
  finish(4);
});
client.on('close', () => finish(4));
setTimeout(() => finish(3), Number(timeoutText) * 1000);
