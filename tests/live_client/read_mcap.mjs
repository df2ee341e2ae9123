// Reads an MCAP file with Foxglove's own readers (@mcap/core, as Foxglove opens a local file), for
// tests/log_readers.rs:
//
//   node read_mcap.mjs FILE
//
// The indexed reader (footer → summary → chunk indexes → each chunk's message indexes, as Foxglove seeks)
// reads every message in log-time order with CRC checks and decodes it with Foxglove's ROS 2 CDR reader
// against the channel's own schema; the stream reader reads the file front to back, checking the CRCs. Prints
// one JSON object: per topic the message count of each reader and the first and last decoded message of the
// indexed one, the statistics record, the metadata names, and the data-section CRC. Exits 1 with one line on
// stderr for a file either reader refuses.
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import { open, readFile } from "node:fs/promises";

const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const bigints = (_key, value) => (typeof value === "bigint" ? Number(value) : value);

async function main() {
  const path = process.argv[2];
  if (!path) {
    console.error("usage: node read_mcap.mjs FILE");
    process.exit(2);
  }
  const decompressHandlers = await loadDecompressHandlers();
  const handle = await open(path, "r");
  const { size } = await handle.stat();
  const readable = {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buffer = new Uint8Array(Number(length));
      await handle.read(buffer, 0, buffer.length, Number(offset));
      return buffer;
    },
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const readers = new Map();
  const topics = {};
  let lastLogTime = -1n;
  let outOfOrder = 0;
  for await (const message of reader.readMessages({ validateCrcs: true })) {
    const channel = reader.channelsById.get(message.channelId);
    let decode = readers.get(channel.id);
    if (!decode) {
      const schema = reader.schemasById.get(channel.schemaId);
      const text = new TextDecoder().decode(schema.data);
      decode = new MessageReader(parse(text, { ros2: true }));
      readers.set(channel.id, decode);
    }
    const decoded = decode.readMessage(message.data);
    const topic = (topics[channel.topic] ??= { indexed: 0, stream: 0 });
    topics[channel.topic].indexed += 1;
    topic.first ??= { log_time: message.logTime, msg: decoded };
    topic.last = { log_time: message.logTime, msg: decoded };
    if (message.logTime < lastLogTime) outOfOrder += 1;
    lastLogTime = message.logTime;
  }
  const metadata = [];
  for await (const record of reader.readMetadata()) metadata.push(record.name);
  await handle.close();

  const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  stream.append(await readFile(path));
  const streamChannels = new Map();
  let dataEnd;
  for (let record; (record = stream.nextRecord()); ) {
    if (record.type === "Channel") streamChannels.set(record.id, record.topic);
    if (record.type === "Message") {
      const topic = streamChannels.get(record.channelId);
      (topics[topic] ??= { indexed: 0, stream: 0 }).stream += 1;
    }
    if (record.type === "DataEnd") dataEnd = record.dataSectionCrc;
  }
  if (!stream.done()) throw new Error("the stream reader did not reach the end of the file");
  const out = {
    topics,
    statistics: reader.statistics,
    chunks: reader.chunkIndexes.length,
    metadata,
    out_of_order: outOfOrder,
    data_section_crc: dataEnd,
  };
  console.log(JSON.stringify(out, bigints));
}

main().catch((error) => {
  console.error(`read_mcap.mjs: ${error.message ?? error}`);
  process.exit(1);
});
