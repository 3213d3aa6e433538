// Reads an MCAP file with the TypeScript reader (@mcap/core), as Foxglove does, and prints what it
// found as JSON: the indexed reader's topics, schemas and message counts, and the stream reader's
// messages in file order, decoded (tests/test_mcap.py compares both with the Python reader).
// Protobuf messages are decoded as Foxglove's parseProtobufSchema does: the schema's
// FileDescriptorSet through protobufjs's descriptor extension, Root.fromDescriptor, the type of the
// schema's name, toObject with defaults (here with 64-bit integers as strings, to compare exactly).
import { open } from "node:fs/promises";
import { readFileSync } from "node:fs";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const path = process.argv[2];
const decompressHandlers = await loadDecompressHandlers();
const fh = await open(path, "r");
const readable = {
  size: async () => BigInt((await fh.stat()).size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    await fh.read(buf, 0, Number(length), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const text = new TextDecoder();
const channels = {};
const decoders = {};
for (const [id, ch] of reader.channelsById) {
  const schema = reader.schemasById.get(ch.schemaId);
  const c = { topic: ch.topic, encoding: ch.messageEncoding, schema: schema.name, schemaEncoding: schema.encoding };
  if (schema.encoding === "protobuf") {
    const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
    root.resolveAll();
    const type = root.lookupType(schema.name);
    c.fields = type.fieldsArray.map((f) => [f.name, f.id, f.type, f.repeated, f.partOf ? f.partOf.name : null]);
    c.enums = Object.fromEntries(Object.values(type.nested ?? {}).filter((n) => n instanceof protobuf.Enum)
      .map((e) => [e.name, e.values]));
    decoders[id] = (data) => type.toObject(type.decode(data), { defaults: true, longs: String });
  } else {
    c.schemaJson = JSON.parse(text.decode(schema.data));
    decoders[id] = (data) => JSON.parse(text.decode(data));
  }
  channels[id] = c;
}
let indexed = 0;
let last = -1n;
let ordered = true;
for await (const m of reader.readMessages()) {
  indexed += 1;
  if (m.logTime < last) ordered = false;
  last = m.logTime;
}
await fh.close();
// the stream reader: every record in file order, CRCs checked
const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(readFileSync(path));
const messages = [];
let record;
while ((record = stream.nextRecord()) !== undefined) {
  if (record.type === "Message") {
    messages.push({ channel: record.channelId, sequence: record.sequence, logTime: record.logTime.toString(),
                    data: decoders[record.channelId](record.data) });
  }
}
// a double that is not finite as its name (JSON has no NaN or Infinity)
const finite = (key, value) => (typeof value === "number" && !Number.isFinite(value) ? String(value) : value);
console.log(JSON.stringify({
  channels, indexed, orderedByLogTime: ordered, streamDone: stream.done(),
  messageCount: reader.statistics ? Number(reader.statistics.messageCount) : null, messages,
}, finite));
