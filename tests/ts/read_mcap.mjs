// Read an MCAP file completely with @mcap/core's indexed reader, CRCs checked.
// Prints one JSON line: message counts per topic, chunk count, first/last log time.
// Exit status 1 with the error on stderr if the file does not read.
import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";
import { open } from "node:fs/promises";

const path = process.argv[2];
const handle = await open(path, "r");
const size = (await handle.stat()).size;
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    await handle.read(buf, 0, Number(length), Number(offset));
    return buf;
  },
};
try {
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
  });
  const topics = new Map([...reader.channelsById.values()].map((c) => [c.id, c.topic]));
  const counts = {};
  let first = null, last = null;
  // validateCrcs: every chunk's CRC is checked as it is read.
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    const topic = topics.get(msg.channelId);
    counts[topic] = (counts[topic] ?? 0) + 1;
    if (first === null) first = msg.logTime;
    last = msg.logTime;
  }
  console.log(JSON.stringify({
    counts,
    chunks: reader.chunkIndexes.length,
    statistics: Number(reader.statistics?.messageCount ?? -1),
    first: first?.toString(), last: last?.toString(),
  }));
} catch (err) {
  console.error(String(err));
  process.exit(1);
} finally {
  await handle.close();
}
