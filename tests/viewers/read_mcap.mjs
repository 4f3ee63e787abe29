// Read an MCAP file the way Foxglove and Lichtblick do: @mcap/core's indexed reader with the
// zstd and lz4 decompressors they ship (@foxglove/wasm-zstd, @foxglove/wasm-lz4), protobuf channels decoded with protobufjs
// from the schema's FileDescriptorSet, JSON channels with JSON.parse. Prints one JSON summary:
// per topic the schema, encodings, message count, first and last log time (ns, as strings),
// the number of messages that failed to decode and the first and last decoded messages; the
// metadata.
import { readFile } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import zstd from "@foxglove/wasm-zstd";
import lz4 from "@foxglove/wasm-lz4";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const [, , path] = process.argv;
const bytes = new Uint8Array(await readFile(path));
await Promise.all([zstd.isLoaded, lz4.isLoaded]);
const readable = {
  size: async () => BigInt(bytes.byteLength),
  read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)),
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: {
    zstd: (buffer, size) => zstd.decompress(buffer, Number(size)),
    lz4: (buffer, size) => lz4(buffer, Number(size)),
  },
});
const decoders = new Map();
const topics = {};
for (const channel of reader.channelsById.values()) {
  const schema = reader.schemasById.get(channel.schemaId);
  let decode;
  if (channel.messageEncoding === "protobuf") {
    const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
    const type = root.lookupType(schema.name);
    decode = (data) =>
      type.toObject(type.decode(data), { longs: String, defaults: true, bytes: Array });
  } else if (channel.messageEncoding === "json") {
    const text = new TextDecoder();
    decode = (data) => JSON.parse(text.decode(data));
  } else {
    decode = () => null; // e.g. ROS 2 cdr: read and counted, not decoded here
  }
  decoders.set(channel.id, decode);
  topics[channel.topic] = {
    schema: schema ? schema.name : "",
    schema_encoding: schema ? schema.encoding : "",
    message_encoding: channel.messageEncoding,
    count: 0,
    first_ns: null,
    last_ns: null,
    decode_errors: 0,
    first: null,
    last: null,
  };
}
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  const entry = topics[channel.topic];
  entry.count += 1;
  const t = message.logTime.toString();
  if (entry.first_ns === null) entry.first_ns = t;
  entry.last_ns = t;
  try {
    const value = decoders.get(message.channelId)(message.data);
    if (entry.first === null && value !== null) entry.first = value;
    if (value !== null) entry.last = value;
  } catch (err) {
    entry.decode_errors += 1;
  }
}
const metadata = {};
for await (const record of reader.readMetadata()) {
  metadata[record.name] = Object.fromEntries(record.metadata);
}
const stats = reader.statistics;
process.stdout.write(
  JSON.stringify(
    {
      topics,
      metadata,
      message_count: stats ? stats.messageCount.toString() : null,
    },
    // Long arrays (mesh points, grid bytes) are summarised by their length.
    (key, value) =>
      typeof value === "bigint"
        ? value.toString()
        : Array.isArray(value) && value.length > 16
          ? { length: value.length }
          : value,
  ),
);
