#!/usr/bin/env node
// Checks a rop recording with Foxglove's TypeScript MCAP library (`@mcap/core` on npm, the
// reader Foxglove Studio itself uses), as a second reference reader beside the Python one.
//
// Usage: node tests/tools/mcap_info.cjs FILE.mcap
//   (with `@mcap/core` and `@foxglove/wasm-zstd` installed where Node finds them, e.g.
//   NODE_PATH=DIR/node_modules after `npm install --prefix DIR @mcap/core @foxglove/wasm-zstd`)
//
// Prints an `mcap info`-style summary: profile, library, message count, time span, chunk
// compression, then one line per channel (topic, schema, count) in channel-id order, the same
// lines as tests/tools/mcap_check.py prints. Reads the indexed summary, then every message
// through the chunk indexes; checks that every message parses as JSON and that the per-channel
// counts match the Statistics record. Exit 1 on a mismatch, 2 on a usage error.
"use strict";

const fs = require("fs");
const { McapIndexedReader } = require("@mcap/core");
const zstd = require("@foxglove/wasm-zstd");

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
  let last = -1n;
  for await (const m of reader.readMessages()) {
    JSON.parse(Buffer.from(m.data).toString("utf8"));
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
