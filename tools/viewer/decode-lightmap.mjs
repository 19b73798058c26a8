// Decode baked GLBs' MOZ_lightmap exactly as the viewer does (lightmap.js), for the tests:
//   node decode-lightmap.mjs baked.glb out.f32 [baked2.glb out2.f32 ...]
// writes each lightmap as float32 linear RGB, row by row from the image's first row (height x
// width x 3), each value the half float the viewer's texture holds times the material's
// lightMapIntensity, and prints one line per file:
// {"file", "width", "height", "encoding", "intensity", "scale", "materials"}.
import { readFile, writeFile } from "node:fs/promises";
import { DataUtils } from "three";
import { EXTENSION, decodeLightmap } from "./lightmap.js";

async function decode(file, out) {
  const glb = new Uint8Array(await readFile(file));
  const view = new DataView(glb.buffer, glb.byteOffset, glb.byteLength);
  if (view.getUint32(0, true) !== 0x46546c67) throw new Error(`${file}: not a GLB`);
  let offset = 12, json = null, bin = null;
  while (offset < view.getUint32(8, true)) {
    const length = view.getUint32(offset, true), type = view.getUint32(offset + 4, true);
    const chunk = glb.subarray(offset + 8, offset + 8 + length);
    if (type === 0x4e4f534a) json = JSON.parse(new TextDecoder().decode(chunk));
    else if (type === 0x004e4942) bin = chunk;
    offset += 8 + length;
  }
  const materials = (json.materials || []).filter((m) => m.extensions && m.extensions[EXTENSION]);
  if (!materials.length) throw new Error(`${file}: no material has ${EXTENSION}`);
  const extension = materials[0].extensions[EXTENSION];
  const image = json.images[json.textures[extension.index].source];
  const bufferView = json.bufferViews[image.bufferView];
  const start = bufferView.byteOffset || 0;
  const encoding = extension.extras && extension.extras.encoding;
  const decoded = decodeLightmap(bin.subarray(start, start + bufferView.byteLength), encoding);
  const intensity = (extension.intensity ?? 1) / decoded.scale; // the material's lightMapIntensity
  const rgb = new Float32Array(decoded.width * decoded.height * 3);
  for (let i = 0, j = 0; i < rgb.length; i += 3, j += 4) {
    for (let c = 0; c < 3; c++) rgb[i + c] = DataUtils.fromHalfFloat(decoded.data[j + c]) * intensity;
  }
  await writeFile(out, rgb);
  return { file, width: decoded.width, height: decoded.height, encoding, intensity: extension.intensity ?? 1,
    scale: decoded.scale, materials: materials.length };
}

const args = process.argv.slice(2);
if (args.length === 0 || args.length % 2) throw new Error("usage: node decode-lightmap.mjs baked.glb out.f32 ...");
for (let i = 0; i < args.length; i += 2) console.log(JSON.stringify(await decode(args[i], args[i + 1])));
