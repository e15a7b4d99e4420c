#!/usr/bin/env node
// Checks a rop recording with Foxglove's TypeScript MCAP library (`@mcap/core` on npm, the
// reader Foxglove Studio itself uses), as a second reference reader beside the Python one.
//
// Usage: node tests/tools/mcap_info.cjs FILE.mcap
//   (with `@mcap/core`, `@foxglove/wasm-zstd`, `@foxglove/rosmsg` and
//   `@foxglove/rosmsg2-serialization` installed where Node finds them, e.g.
//   NODE_PATH=DIR/node_modules after `npm install --prefix DIR @mcap/core @foxglove/wasm-zstd
//   @foxglove/rosmsg @foxglove/rosmsg2-serialization`)
//
// Prints an `mcap info`-style summary: profile, library, message count, time span, chunk
// compression, then one line per channel (topic, schema, count) in channel-id order, the same
// lines as tests/tools/mcap_check.py prints. Reads the indexed summary, then every message
// through the chunk indexes; decodes every message by its channel's message encoding (cdr: the
// ros2msg schema parsed by @foxglove/rosmsg and read by @foxglove/rosmsg2-serialization, what
// Foxglove Studio does; json: JSON.parse), checks the decoded header against the message's log
// time and sequence, and that the per-channel counts match the Statistics record. Exit 1 on a
// mismatch, 2 on a usage error.
"use strict";

const fs = require("fs");
const { McapIndexedReader } = require("@mcap/core");
const zstd = require("@foxglove/wasm-zstd");
const { parse: parseRosmsg } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

// One decoder per channel: (bytes) => decoded message with a `header` {seq, time_ns, ...}.
function decoderFor(channel, schema) {
  if (channel.messageEncoding === "json") {
    if (!schema || schema.encoding !== "jsonschema") throw new Error(`${channel.topic}: json channel without a jsonschema`);
    return (data) => JSON.parse(Buffer.from(data).toString("utf8"));
  }
  if (channel.messageEncoding === "cdr") {
    if (!schema || schema.encoding !== "ros2msg") throw new Error(`${channel.topic}: cdr channel without a ros2msg schema`);
    const defs = parseRosmsg(new TextDecoder().decode(schema.data), { ros2: true });
    const reader = new MessageReader(defs);
    return (data) => reader.readMessage(data);
  }
  throw new Error(`${channel.topic}: unsupported message encoding ${channel.messageEncoding}`);
}

async function main() {
  const path = process.argv[2];
  if (!path) {
    process.stderr.write("usage: node tests/tools/mcap_info.cjs FILE.mcap\n");
    return 2;
  }
  await zstd.isLoaded;
  const fd = fs.openSync(path, "r");
  const readable = {
    size: async () => BigInt(fs.fstatSync(fd).size),
    read: async (offset, size) => {
      const buf = Buffer.alloc(Number(size));
      fs.readSync(fd, buf, 0, Number(size), Number(offset));
      return new Uint8Array(buf.buffer, buf.byteOffset, buf.byteLength);
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: {
      zstd: (buffer, decompressedSize) => zstd.decompress(buffer, Number(decompressedSize)),
    },
  });
  const stats = reader.statistics;
  if (!stats) {
    process.stderr.write(`${path}: no Statistics record in the summary\n`);
    return 1;
  }
  const compression = new Set(reader.chunkIndexes.map((c) => c.compression || "none"));
  const span = Number(stats.messageEndTime - stats.messageStartTime) / 1e9;
  console.log(`profile: ${reader.header.profile}`);
  console.log(`library: ${reader.header.library}`);
  console.log(`messages: ${stats.messageCount}`);
  console.log(`duration: ${span.toFixed(3)} s`);
  console.log(`chunks: ${reader.chunkIndexes.length} (${[...compression].join(", ")})`);
  console.log(`channels: ${reader.channelsById.size}, schemas: ${reader.schemasById.size}`);

  const counts = new Map();
  const decoders = new Map();
  let last = -1n;
  for await (const m of reader.readMessages()) {
    let decode = decoders.get(m.channelId);
    if (!decode) {
      const ch = reader.channelsById.get(m.channelId);
      decode = decoderFor(ch, reader.schemasById.get(ch.schemaId));
      decoders.set(m.channelId, decode);
    }
    const h = decode(m.data).header;
    if (BigInt(h.time_ns) !== m.logTime || Number(BigInt(h.seq) & 0xffffffffn) !== m.sequence) {
      process.stderr.write(
        `message of channel ${m.channelId}: header time ${h.time_ns} seq ${h.seq}, ` +
          `log time ${m.logTime} sequence ${m.sequence}\n`,
      );
      return 1;
    }
    if (m.logTime < last) {
      process.stderr.write(`message of channel ${m.channelId} out of log-time order\n`);
      return 1;
    }
    last = m.logTime;
    counts.set(m.channelId, (counts.get(m.channelId) || 0) + 1);
  }
  let bad = 0;
  const ids = [...reader.channelsById.keys()].sort((a, b) => a - b);
  for (const id of ids) {
    const ch = reader.channelsById.get(id);
    const schema = reader.schemasById.get(ch.schemaId);
    const n = counts.get(id) || 0;
    const want = Number(stats.channelMessageCounts.get(id) || 0n);
    console.log(`${ch.topic} ${schema ? schema.name : "?"} ${n}`);
    if (n !== want) {
      process.stderr.write(`${ch.topic}: read ${n} messages, Statistics says ${want}\n`);
      bad += 1;
    }
  }
  fs.closeSync(fd);
  return bad ? 1 : 0;
}

main().then(
  (code) => process.exit(code),
  (e) => {
    process.stderr.write(`mcap_info: ${e && e.stack ? e.stack : e}\n`);
    process.exit(1);
  },
);
