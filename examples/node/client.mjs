// The shortest complete pegtwin twin client in Node: MQTT.js and msgpack, no pegtwin code.
// node examples/node/client.mjs [mqtt://127.0.0.1:1883] [score | --game ID]
import { decode, encode } from '@msgpack/msgpack';
import mqtt from 'mqtt';
import { twinClient } from './fk.js';

const [url = 'mqtt://127.0.0.1:1883', what = '26', id] = process.argv.slice(2);
const follow = what === '--game';
const gameId = follow ? id : `node-${Math.random().toString(16).slice(2, 10)}`;
const client = mqtt.connect(url, { protocolVersion: 5 });
const timer = setTimeout(() => { console.error('timed out'); process.exit(1); }, 600_000);
client.on('connect', () => twinClient(client, {
  gameId, score: follow ? null : Number(what), encode, decode: (b) => decode(b, { useBigInt64: false }),
  print: (line) => console.log(line),
  done: (code) => { clearTimeout(timer); client.end(false, {}, () => process.exit(code)); },
}));
client.on('error', (err) => { console.error(`mqtt: ${err.message}`); process.exit(1); });
