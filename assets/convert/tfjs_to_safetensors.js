#!/usr/bin/env node
// Converts a TensorFlow.js layers model (topology + weight shards) into one safetensors
// file of float32 tensors named by their TF.js weight names. The Keras topology goes into
// __metadata__ so the C++ side builds the network from data, not from a hard-coded list.
//
// usage: tfjs_to_safetensors.js MODEL_JS OUT.safetensors [--source TEXT]
//
// MODEL_JS is model.json or a UMD bundle of it (nsfwjs ships model.min.js); shards are
// found beside it by the manifest's paths, as-is, with ".min.js" or ".bin" appended.
// Only Node's standard library is used.
'use strict';
const fs = require('fs');
const path = require('path');
const vm = require('vm');

function die(msg) {
  process.stderr.write(`tfjs_to_safetensors: error: ${msg}\n`);
  process.exit(1);
}

// Evaluates a UMD bundle in an empty context (no require, no process): the package is
// hash-checked, but its code still only needs to hand back a value.
function loadUmd(file) {
  const code = fs.readFileSync(file, 'utf8');
  const sandbox = { module: { exports: {} } };
  sandbox.exports = sandbox.module.exports;
  vm.runInNewContext(code, sandbox, { filename: file, timeout: 30000 });
  return sandbox.module.exports;
}

function loadModel(file) {
  if (file.endsWith('.json')) return JSON.parse(fs.readFileSync(file, 'utf8'));
  return loadUmd(file);
}

function loadShard(dir, name) {
  for (const candidate of [name, `${name}.min.js`, `${name}.bin`]) {
    const p = path.join(dir, candidate);
    if (!fs.existsSync(p)) continue;
    if (p.endsWith('.js')) {
      const value = loadUmd(p);
      if (typeof value !== 'string') die(`${p}: expected the bundle to return a base64 string`);
      return Buffer.from(value, 'base64');
    }
    return fs.readFileSync(p);
  }
  die(`weight shard '${name}' not found in ${dir}`);
}

const f16 = new Float32Array(1);
const u32 = new Uint32Array(f16.buffer);
function halfToFloat(h) {
  const s = (h & 0x8000) << 16, e = (h >> 10) & 0x1f, m = h & 0x3ff;
  if (e === 0) return (s ? -1 : 1) * m * Math.pow(2, -24);
  if (e === 31) { u32[0] = s | 0x7f800000 | (m << 13); return f16[0]; }
  u32[0] = s | ((e + 112) << 23) | (m << 13);
  return f16[0];
}

// Returns [Float32Array, bytes consumed] for one manifest entry starting at `offset`.
function decode(entry, buf, offset) {
  const n = entry.shape.reduce((a, b) => a * b, 1);
  const out = new Float32Array(n);
  const q = entry.quantization;
  if (entry.dtype !== 'float32') die(`${entry.name}: unsupported dtype ${entry.dtype}`);
  const need = (bytes) => {
    if (offset + bytes > buf.length) die(`${entry.name}: weight data truncated (shards too short)`);
    return bytes;
  };
  if (!q) {
    const bytes = need(4 * n);
    for (let i = 0; i < n; ++i) out[i] = buf.readFloatLE(offset + 4 * i);
    return [out, bytes];
  }
  if (q.dtype === 'uint8' || q.dtype === 'uint16') {
    const width = q.dtype === 'uint8' ? 1 : 2;
    if (typeof q.scale !== 'number' || typeof q.min !== 'number') die(`${entry.name}: affine quantisation without min/scale`);
    const bytes = need(width * n);
    // Double arithmetic, one rounding to float32: the nearest value to min + scale * q.
    for (let i = 0; i < n; ++i) {
      const v = width === 1 ? buf[offset + i] : buf.readUInt16LE(offset + 2 * i);
      out[i] = q.min + q.scale * v;
    }
    return [out, bytes];
  }
  if (q.dtype === 'float16') {
    const bytes = need(2 * n);
    for (let i = 0; i < n; ++i) out[i] = halfToFloat(buf.readUInt16LE(offset + 2 * i));
    return [out, bytes];
  }
  die(`${entry.name}: unsupported quantisation ${q.dtype}`);
}

function writeSafetensors(file, tensors, metadata) {
  const names = Object.keys(tensors).sort();
  const header = { __metadata__: metadata };
  let offset = 0;
  for (const name of names) {
    const t = tensors[name];
    header[name] = { dtype: 'F32', shape: t.shape, data_offsets: [offset, offset + 4 * t.data.length] };
    offset += 4 * t.data.length;
  }
  let json = JSON.stringify(header);
  json += ' '.repeat((8 - (Buffer.byteLength(json) % 8)) % 8);  // keep tensor data 8-byte aligned
  const headerBytes = Buffer.from(json, 'utf8');
  const out = Buffer.alloc(8 + headerBytes.length + offset);
  out.writeBigUInt64LE(BigInt(headerBytes.length), 0);
  headerBytes.copy(out, 8);
  let pos = 8 + headerBytes.length;
  for (const name of names) {
    const d = tensors[name].data;
    for (let i = 0; i < d.length; ++i, pos += 4) out.writeFloatLE(d[i], pos);
  }
  fs.mkdirSync(path.dirname(file), { recursive: true });
  const tmp = `${file}.tmp-${process.pid}`;
  try {
    fs.writeFileSync(tmp, out);
    fs.renameSync(tmp, file);
  } catch (e) {
    try { fs.unlinkSync(tmp); } catch (_) { /* nothing to clean */ }
    die(`${file}: cannot write (${e.message})`);
  }
}

function main() {
  const args = process.argv.slice(2);
  let source = '';
  const pos = [];
  for (let i = 0; i < args.length; ++i) {
    if (args[i] === '--source') source = args[++i] || '';
    else pos.push(args[i]);
  }
  if (pos.length !== 2) die('usage: tfjs_to_safetensors.js MODEL_JS OUT.safetensors [--source TEXT]');
  const [modelFile, outFile] = pos;
  let model;
  try {
    model = loadModel(modelFile);
  } catch (e) {
    die(`${modelFile}: cannot load (${e.message})`);
  }
  if (!model || !model.modelTopology || !Array.isArray(model.weightsManifest))
    die(`${modelFile}: not a TF.js layers model (no modelTopology/weightsManifest)`);
  const topo = model.modelTopology.model_config ? model.modelTopology.model_config : model.modelTopology;
  if (!topo.config || !Array.isArray(topo.config.layers)) die(`${modelFile}: topology has no layer list`);

  const tensors = {};
  const dir = path.dirname(modelFile);
  for (const group of model.weightsManifest) {
    const buf = Buffer.concat(group.paths.map((p) => loadShard(dir, p)));
    let offset = 0;
    for (const entry of group.weights) {
      const [data, bytes] = decode(entry, buf, offset);
      offset += bytes;
      if (tensors[entry.name]) die(`${entry.name}: appears twice in the manifest`);
      tensors[entry.name] = { shape: entry.shape, data };
    }
    if (offset !== buf.length) die(`shards of ${group.paths.join(',')} hold ${buf.length} bytes, manifest describes ${offset}`);
  }
  const metadata = {
    format: 'keras-tfjs',
    keras_version: String(model.modelTopology.keras_version || ''),
    keras_model_config: JSON.stringify(topo),
  };
  if (source) metadata.source = source;
  writeSafetensors(outFile, tensors, metadata);
  const count = Object.keys(tensors).length;
  process.stdout.write(`wrote ${outFile} (${count} tensors)\n`);
}

main();
