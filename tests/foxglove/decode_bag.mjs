// Decode every message of an MCAP bag with Foxglove's own parsers, as the Foxglove app does:
// @mcap/core's indexed reader (the summary and chunk indexes must be right), @foxglove/rosmsg's
// parse(schema, {ros2: true}) and @foxglove/rosmsg2-serialization's MessageReader.
// Prints one JSON object: per topic the schema, the message count, the first decoding error and
// the first message decoded; exits 0 even when messages fail (the caller judges), 2 when the
// file cannot be opened as an indexed MCAP at all.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const path = process.argv[2];
const toJson = (_key, value) =>
  typeof value === "bigint" ? Number(value) : ArrayBuffer.isView(value) ? Array.from(value) : value;

const handle = await open(path, "r");
try {
  let reader;
  try {
    reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers: await loadDecompressHandlers(),
    });
  } catch (err) {
    console.log(JSON.stringify({ error: `not an indexed MCAP: ${err.message}` }));
    process.exit(2);
  }
  const readers = new Map(); // schema id -> MessageReader or the parse error
  const topics = {};
  for (const channel of reader.channelsById.values()) {
    const schema = reader.schemasById.get(channel.schemaId);
    topics[channel.topic] = { schema: schema?.name, encoding: channel.messageEncoding, count: 0, errors: 0, error: null, first: null };
    if (!readers.has(channel.schemaId)) {
      try {
        readers.set(channel.schemaId, new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true })));
      } catch (err) {
        readers.set(channel.schemaId, err);
      }
    }
  }
  for await (const message of reader.readMessages()) {
    const channel = reader.channelsById.get(message.channelId);
    const entry = topics[channel.topic];
    entry.count += 1;
    const decoder = readers.get(channel.schemaId);
    try {
      if (decoder instanceof Error) throw decoder;
      const decoded = decoder.readMessage(message.data);
      if (entry.first === null) entry.first = decoded;
    } catch (err) {
      entry.errors += 1;
      entry.error ??= err.message;
    }
  }
  console.log(JSON.stringify({ profile: reader.header.profile, topics }, toJson));
} finally {
  await handle.close();
}
