// Follows one game on a Foxglove WebSocket endpoint with the protocol's reference client (@foxglove/ws-protocol).
//
// usage: node foxglove_client.js WS_URL GAME_ID[,GAME_ID...] SECONDS [MIN_TF_MESSAGES]
// Connects, waits for the game's tf and scene channels to be advertised, subscribes to both, counts what
// arrives for SECONDS (or until MIN_TF_MESSAGES tf messages when given and SECONDS passes), unsubscribes,
// checks that nothing more arrives, and prints one JSON line with what it saw.
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const [url, gameId, secondsText, minTfText] = process.argv.slice(2);
if (!url || !gameId || !secondsText) {
  console.error("usage: node foxglove_client.js WS_URL GAME_ID SECONDS [MIN_TF_MESSAGES]");
  process.exit(2);
}
const seconds = Number(secondsText);
const minTf = Number(minTfText || 0);

// One connection (one subscriber) per game id; GAME_ID may list several, comma-separated.
function follow(gameId) {
  return new Promise((resolve) => {
    const want = { tf: `/pegtwin/${gameId}/tf`, scene: `/pegtwin/${gameId}/scene` };
    const out = {
      gameId, serverName: null, advertised: [], schemas: {}, statuses: [], subscribedAt: null, firstScene: null,
      firstTf: null, counts: { tf: 0, scene: 0 }, bytes: { tf: 0, scene: 0 }, tfTimes: [], afterUnsubscribe: 0,
      error: null,
    };
    const byChannel = new Map(); // channel id -> kind
    const subs = new Map(); // subscription id -> kind
    let unsubscribed = false;
    let done = false;
    const t0 = Date.now();
    const now = () => (Date.now() - t0) / 1000;
    // foxglove-sdk's server speaks the ws-protocol spec under the subprotocol name "foxglove.sdk.v1"; the
    // Foxglove app offers both names, and so does this client.
    const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
    const client = new FoxgloveClient({ ws });
    const finish = () => {
      if (done) return;
      done = true;
      clearTimeout(timer);
      const times = out.tfTimes;
      const gaps = times.slice(1).map((t, i) => t - times[i]).sort((a, b) => a - b);
      out.tfRateHz = times.length > 1 ? (times.length - 1) / (times[times.length - 1] - times[0]) : 0;
      out.tfGapP99 = gaps.length ? gaps[Math.min(gaps.length - 1, Math.floor(gaps.length * 0.99))] : null;
      out.tfGapMax = gaps.length ? gaps[gaps.length - 1] : null;
      delete out.tfTimes;
      try { client.close(); } catch (e) { /* already closed */ }
      resolve(out);
    };
    const fail = (msg) => {
      out.error = msg;
      finish();
    };
    const timer = setTimeout(() => fail("timed out"), (seconds * 3 + 30) * 1000);
    const stop = () => {
      if (minTf && out.counts.tf < minTf && now() < seconds * 3) {
        setTimeout(stop, 200);
        return;
      }
      out.receivedFor = now() - out.subscribedAt;
      for (const id of subs.keys()) client.unsubscribe(id);
      // Messages already on the wire may still land; give them a moment, then count what comes after.
      setTimeout(() => {
        unsubscribed = true;
        setTimeout(finish, 1000);
      }, 300);
    };
    client.on("serverInfo", (info) => { out.serverName = info.name; });
    client.on("status", (st) => out.statuses.push({ level: st.level, message: st.message }));
    client.on("error", (e) => fail(String(e && e.message ? e.message : e)));
    client.on("advertise", (channels) => {
      for (const ch of channels) {
        out.advertised.push(ch.topic);
        out.schemas[ch.topic] = { encoding: ch.encoding, schemaName: ch.schemaName, schemaEncoding: ch.schemaEncoding };
        for (const [kind, topic] of Object.entries(want)) {
          if (ch.topic === topic && !byChannel.has(ch.id)) byChannel.set(ch.id, kind);
        }
      }
      if (byChannel.size === 2 && subs.size === 0) {
        out.subscribedAt = now();
        for (const [id, kind] of byChannel) subs.set(client.subscribe(id), kind);
        setTimeout(stop, seconds * 1000);
      }
    });
    client.on("message", ({ subscriptionId, data }) => {
      if (unsubscribed) {
        out.afterUnsubscribe += 1;
        return;
      }
      const kind = subs.get(subscriptionId);
      if (!kind) return;
      out.counts[kind] += 1;
      out.bytes[kind] += data.byteLength;
      if (kind === "scene" && out.firstScene === null) out.firstScene = now() - out.subscribedAt;
      if (kind === "tf") {
        if (out.firstTf === null) out.firstTf = now() - out.subscribedAt;
        out.tfTimes.push(now());
      }
    });
  });
}

const ids = gameId.split(",");
Promise.all(ids.map(follow)).then((results) => {
  const single = results.length === 1;
  // exit once the line is written: stdout to a pipe is asynchronous, and exiting at once cut longer reports at 64 KiB
  const code = results.some((r) => r.error) ? 1 : 0;
  process.stdout.write(JSON.stringify(single ? results[0] : { games: results }) + "\n", () => process.exit(code));
});
