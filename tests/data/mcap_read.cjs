const fs = require("fs/promises");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const fzstd = require("fzstd");
const decompressHandlers = { zstd: (data, size) => fzstd.decompress(data, new Uint8Array(Number(size))) };
async function main() {
  const path = process.argv[2];
  const fh = await fs.open(path, "r");
  const readable = {
    size: async () => BigInt((await fh.stat()).size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      await fh.read(buf, 0, Number(length), Number(offset));
      return buf;
    },
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const counts = {};
  let bad = 0;
  const dec = new TextDecoder();
  for await (const msg of reader.readMessages()) {
    const ch = reader.channelsById.get(msg.channelId);
    counts[ch.topic] = (counts[ch.topic] || 0) + 1;
    try { JSON.parse(dec.decode(msg.data)); } catch (e) { bad++; }
  }
  const schemas = {};
  for (const [id, s] of reader.schemasById) schemas[id] = s.name;
  const meta = [];
  for await (const m of reader.readMetadata()) meta.push(m.name);
  const att = [];
  for await (const a of reader.readAttachments()) att.push(a.name);
  console.log(JSON.stringify({ counts, bad, schemas: Object.values(schemas), metadata: meta, attachments: att, chunks: reader.chunkIndexes.length, compression: [...new Set(reader.chunkIndexes.map(c => c.compression))] }));
  await fh.close();
}
main().catch((e) => { console.error(e); process.exit(1); });
