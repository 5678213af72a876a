// Validate MCAP files with @mcap/core, each file on its own: the streaming reader
// reads every record to the footer and checks every chunk's CRC; the indexed
// reader reads the summary and the index and every message again, CRCs checked,
// and the counts must agree. One JSON line per file on stdout; exit status 1 if
// any file fails. tests/test_split.py checks each part of a split run with it.
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";
import { readFile } from "node:fs/promises";

const decompressHandlers = {
  zstd: (data, size) => decompress(data, new Uint8Array(Number(size))),
};

async function check(path) {
  const bytes = new Uint8Array(await readFile(path));
  const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  stream.append(bytes);
  let streamed = 0;
  let footer = false;
  for (let record; (record = stream.nextRecord()); ) {
    if (record.type === "Message") streamed += 1;
    if (record.type === "Footer") footer = true;
  }
  if (!stream.done() || !footer) throw new Error("the stream reader did not reach the footer");
  const readable = {
    size: async () => BigInt(bytes.length),
    read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
  };
  const indexed = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  let read = 0;
  for await (const _ of indexed.readMessages({ validateCrcs: true })) read += 1;
  const counted = Number(indexed.statistics?.messageCount ?? -1n);
  if (read !== streamed || counted !== streamed) {
    throw new Error(`messages: streamed ${streamed}, indexed ${read}, statistics ${counted}`);
  }
  const metadata = [];
  for await (const m of indexed.readMetadata()) metadata.push(m.name);
  return { messages: streamed, chunks: indexed.chunkIndexes.length, metadata };
}

let failed = false;
for (const path of process.argv.slice(2)) {
  try {
    console.log(JSON.stringify({ file: path, ok: true, ...(await check(path)) }));
  } catch (err) {
    failed = true;
    console.log(JSON.stringify({ file: path, ok: false, error: String(err?.message ?? err) }));
  }
}
process.exit(failed ? 1 : 0);
