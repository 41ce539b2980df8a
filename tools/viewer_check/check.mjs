// Reads a silog log with the libraries Foxglove and Lichtblick use to load MCAP files with ROS 2
// data (@mcap/core, @foxglove/rosmsg, @foxglove/rosmsg2-serialization) and checks what their Image
// and 3D panels need: every schema parses, every message decodes, images are JPEG, and every
// frame id an image, path or marker names is connected to the fixed frame through /tf and
// /tf_static. Prints a JSON summary; exits 1 on the first problem.
import { readFile } from "node:fs/promises";

import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { McapIndexedReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

function fail(message) {
  console.error(`viewer check failed: ${message}`);
  process.exit(1);
}

const path = process.argv[2];
if (!path) fail("usage: node check.mjs LOG.mcap");
const bytes = new Uint8Array(await readFile(path));
const readable = {
  size: async () => BigInt(bytes.length),
  read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)),
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: await loadDecompressHandlers(),
});

const decoders = new Map();
for (const [id, schema] of reader.schemasById) {
  if (schema.encoding !== "ros2msg") fail(`schema ${schema.name} has encoding ${schema.encoding}`);
  const definitions = parse(new TextDecoder().decode(schema.data), { ros2: true });
  decoders.set(id, new MessageReader(definitions));
}

const parents = new Map(); // child frame -> parent frame
const referenced = new Set();
const counts = {};
let jpegImages = 0;
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  if (channel.messageEncoding !== "cdr") fail(`${channel.topic} is ${channel.messageEncoding}`);
  const decoded = decoders.get(channel.schemaId).readMessage(message.data);
  counts[channel.topic] = (counts[channel.topic] ?? 0) + 1;
  if (channel.topic === "/tf" || channel.topic === "/tf_static") {
    for (const t of decoded.transforms) parents.set(t.child_frame_id, t.header.frame_id);
  } else if (decoded.header) {
    referenced.add(decoded.header.frame_id);
  }
  if (channel.topic.endsWith("/image")) {
    if (decoded.format !== "jpeg") fail(`${channel.topic}: format ${decoded.format}`);
    if (decoded.data[0] !== 0xff || decoded.data[1] !== 0xd8) fail(`${channel.topic}: not JPEG`);
    jpegImages += 1;
  }
  if (channel.topic === "/ego/future_path" && decoded.poses.length === 0) {
    fail("/ego/future_path has no poses");
  }
}

const fixedFrame = "odom";
for (const frame of referenced) {
  let current = frame;
  const seen = new Set();
  while (current !== fixedFrame) {
    if (seen.has(current) || !parents.has(current)) {
      fail(`frame ${frame} is not connected to ${fixedFrame}`);
    }
    seen.add(current);
    current = parents.get(current);
  }
}
console.log(JSON.stringify({ counts, jpegImages, frames: [...referenced].sort() }));
