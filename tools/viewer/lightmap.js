// MOZ_lightmap for three.js's GLTFLoader, with baker's RGBE8 lightmaps.
//
//   import { MOZLightmapExtension } from "./lightmap.js";
//   loader.register((parser) => new MOZLightmapExtension(parser));
//
// A material's MOZ_lightmap {index, texCoord, intensity} becomes material.lightMap on UV channel
// texCoord (three's "uv1" for TEXCOORD_1) with lightMapIntensity = intensity. three.js adds
// lightMap * lightMapIntensity to the irradiance of its physically based materials, which then
// reflect albedo / pi of it: the lightmap holds irradiance E, exactly what that reads.
//
// baker's lightmap image is RGBE8 in an RGBA PNG (extras.encoding "RGBE8"):
//   (r, g, b) = (R, G, B) * 2^(A - 136) where A > 0, else 0.
// Encoded texels must not be filtered, so the PNG is decoded here, on the CPU, from its own
// bytes (the browser's image decoding could premultiply alpha or convert colours), into a
// half-float texture that the GPU filters bilinearly like any linear lightmap. Half float holds
// 5e-5 to 65504: the values are scaled by a power of two so the largest sits near 2^14, and
// lightMapIntensity divides that back out. An image without extras.encoding is taken as a plain
// texture (linear, as MOZ_lightmap's other writers store it).

import { DataTexture, DataUtils, HalfFloatType, LinearFilter, ClampToEdgeWrapping, RGBAFormat,
  LinearSRGBColorSpace } from "three";
import { unzlibSync } from "three/addons/libs/fflate.module.js";

export const EXTENSION = "MOZ_lightmap";

// PNG bytes (Uint8Array) -> {width, height, channels, data: Uint8Array} of 8-bit, non-interlaced
// grey, RGB, grey + alpha or RGBA images: what baker writes, read exactly as stored.
export function decodePng(bytes) {
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const signature = [137, 80, 78, 71, 13, 10, 26, 10];
  if (!signature.every((b, i) => bytes[i] === b)) throw new Error("not a PNG");
  let offset = 8, width = 0, height = 0, channels = 0;
  const idat = [];
  while (offset < bytes.length) {
    const length = view.getUint32(offset);
    const type = String.fromCharCode(...bytes.subarray(offset + 4, offset + 8));
    const body = bytes.subarray(offset + 8, offset + 8 + length);
    if (type === "IHDR") {
      width = view.getUint32(offset + 8);
      height = view.getUint32(offset + 12);
      const [depth, colour, , , interlace] = body.subarray(8, 13);
      channels = { 0: 1, 2: 3, 4: 2, 6: 4 }[colour];
      if (depth !== 8 || !channels || interlace !== 0) {
        throw new Error(`PNG of bit depth ${depth}, colour type ${colour}, interlace ${interlace} is not read here`);
      }
    } else if (type === "IDAT") {
      idat.push(body);
    } else if (type === "IEND") {
      break;
    }
    offset += 12 + length;
  }
  const compressed = new Uint8Array(idat.reduce((n, c) => n + c.length, 0));
  idat.reduce((at, c) => (compressed.set(c, at), at + c.length), 0);
  const raw = unzlibSync(compressed);
  const stride = width * channels;
  const data = new Uint8Array(stride * height);
  for (let y = 0; y < height; y++) {
    const filter = raw[y * (stride + 1)];
    const line = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    const out = data.subarray(y * stride, (y + 1) * stride);
    const up = y > 0 ? data.subarray((y - 1) * stride, y * stride) : new Uint8Array(stride);
    for (let x = 0; x < stride; x++) {
      const a = x >= channels ? out[x - channels] : 0;
      const b = up[x];
      const c = x >= channels ? up[x - channels] : 0;
      let predictor = 0;
      if (filter === 1) predictor = a;
      else if (filter === 2) predictor = b;
      else if (filter === 3) predictor = (a + b) >> 1;
      else if (filter === 4) {
        const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
        predictor = pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      } else if (filter !== 0) throw new Error(`PNG filter ${filter} is not valid`);
      out[x] = (line[x] + predictor) & 255;
    }
  }
  return { width, height, channels, data };
}

// RGBA8 RGBE texels -> Float32Array of linear RGBA (alpha 1), the decode above.
export function decodeRGBE(rgba) {
  const out = new Float32Array(rgba.length);
  for (let i = 0; i < rgba.length; i += 4) {
    const scale = rgba[i + 3] > 0 ? 2 ** (rgba[i + 3] - 136) : 0;
    out[i] = rgba[i] * scale;
    out[i + 1] = rgba[i + 1] * scale;
    out[i + 2] = rgba[i + 2] * scale;
    out[i + 3] = 1;
  }
  return out;
}

// Linear RGBA float values -> {data: Uint16Array of half floats, scale}: the values times scale,
// a power of two that puts the largest near 2^14 (half float's range is 6e-5 .. 65504).
export function toHalfFloats(linear) {
  let largest = 0;
  for (let i = 0; i < linear.length; i++) if ((i & 3) !== 3 && linear[i] > largest) largest = linear[i];
  const scale = largest > 0 ? 2 ** (14 - Math.ceil(Math.log2(largest))) : 1;
  const data = new Uint16Array(linear.length);
  for (let i = 0; i < linear.length; i++) data[i] = DataUtils.toHalfFloat((i & 3) === 3 ? 1 : linear[i] * scale);
  return { data, scale };
}

// The lightmap image's PNG bytes -> {width, height, data (half floats), scale}, as the viewer
// draws it; `encoding` is the image's extras.encoding ("RGBE8", or undefined for plain 8-bit).
export function decodeLightmap(bytes, encoding) {
  const png = decodePng(bytes);
  const rgba = new Uint8Array(png.width * png.height * 4);
  for (let i = 0, j = 0; i < rgba.length; i += 4, j += png.channels) {
    const grey = png.channels < 3;
    rgba[i] = png.data[j];
    rgba[i + 1] = png.data[grey ? j : j + 1];
    rgba[i + 2] = png.data[grey ? j : j + 2];
    rgba[i + 3] = png.channels === 4 ? png.data[j + 3] : png.channels === 2 ? png.data[j + 1] : 255;
  }
  let linear;
  if (encoding === "RGBE8") {
    if (png.channels !== 4) throw new Error("an RGBE8 lightmap must be an RGBA PNG");
    linear = decodeRGBE(rgba);
  } else if (encoding === undefined) {
    linear = new Float32Array(rgba.length);
    for (let i = 0; i < rgba.length; i++) linear[i] = (i & 3) === 3 ? 1 : rgba[i] / 255;
  } else {
    throw new Error(`lightmap encoding ${encoding} is not known`);
  }
  const { data, scale } = toHalfFloats(linear);
  return { width: png.width, height: png.height, data, scale };
}

export class MOZLightmapExtension {
  constructor(parser) {
    this.parser = parser;
    this.name = EXTENSION;
    this.textures = new Map(); // glTF texture index -> Promise of {texture, scale}
  }

  extendMaterialParams(materialIndex, materialParams) {
    const definition = this.parser.json.materials[materialIndex];
    const extension = definition.extensions && definition.extensions[EXTENSION];
    if (!extension) return Promise.resolve();
    return this.loadLightmap(extension.index, extension.extras || {}).then(({ texture, scale }) => {
      const texCoord = extension.texCoord ?? 1;
      const lightMap = texCoord === 0 ? texture : Object.assign(texture.clone(), { channel: texCoord });
      materialParams.lightMap = lightMap;
      materialParams.lightMapIntensity = (extension.intensity ?? 1) / scale;
    });
  }

  loadLightmap(textureIndex, extras) {
    if (!this.textures.has(textureIndex)) {
      this.textures.set(textureIndex, this.imageBytes(textureIndex).then((bytes) => {
        const image = decodeLightmap(bytes, extras.encoding);
        const texture = new DataTexture(image.data, image.width, image.height, RGBAFormat, HalfFloatType);
        texture.name = this.parser.json.textures[textureIndex].name || "lightmap";
        texture.flipY = false; // glTF's row 0 is v = 0, as WebGL's first row
        texture.colorSpace = LinearSRGBColorSpace;
        texture.magFilter = LinearFilter;
        texture.minFilter = LinearFilter;
        texture.wrapS = texture.wrapT = ClampToEdgeWrapping;
        texture.generateMipmaps = false;
        texture.needsUpdate = true;
        texture.userData.encoding = extras.encoding ?? "8-bit linear";
        texture.userData.scale = image.scale;
        return { texture, scale: image.scale };
      }));
    }
    return this.textures.get(textureIndex);
  }

  async imageBytes(textureIndex) {
    const json = this.parser.json;
    const image = json.images[json.textures[textureIndex].source];
    if (image.bufferView !== undefined) {
      return new Uint8Array(await this.parser.getDependency("bufferView", image.bufferView));
    }
    const url = new URL(image.uri, new URL(this.parser.options.path || "./", globalThis.location?.href ?? "file:///"));
    return new Uint8Array(await (await fetch(url)).arrayBuffer());
  }
}
