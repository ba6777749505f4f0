// Poses a glTF file with three.js (GLTFLoader + MeshoptDecoder) and prints every skinned vertex's world position.
//
// Usage: node tests/three_pose.mjs FILE.glb ANIMATION_INDEX TIME [all]
// Prints a JSON object {"primitives": [[node, primitive, vertexCount], ...], "positions": [x, y, z, ...]}: the
// skinned meshes (every mesh with "all", e.g. for a baked file) in node order, then primitive order (dqtool
// pose's .npy order), each vertex skinned (and morphed)
// by SkinnedMesh.getVertexPosition, three.js's own CPU skinning, then put in world space.  Materials are replaced
// by empty ones before loading: textures need a DOM to decode, and skinning does not look at them.  FILE is a
// .glb, or a .gltf whose buffers are data URIs (Node's fetch reads no file: URL).
import { readFile } from "node:fs/promises";
import path from "node:path";
import { fileURLToPath } from "node:url";

// three's FileLoader reports progress with the browser's ProgressEvent while it fetches a data URI buffer.
globalThis.ProgressEvent ??= class ProgressEvent extends Event {
  constructor(type, init = {}) {
    super(type);
    Object.assign(this, init);
  }
};

const repoRoot = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "..");
const threeRoot = path.join(repoRoot, "node_modules", "three");
const THREE = await import(path.join(threeRoot, "build/three.module.js"));
const { GLTFLoader } = await import(path.join(threeRoot, "examples/jsm/loaders/GLTFLoader.js"));
const { MeshoptDecoder } = await import(path.join(threeRoot, "examples/jsm/libs/meshopt_decoder.module.js"));

function strippedDocument(doc) {
  doc.materials = (doc.materials || []).map(() => ({}));
  delete doc.textures;
  delete doc.images;
  delete doc.samplers;
  return doc;
}

function withoutTextures(bytes) {
  if (new TextDecoder().decode(bytes.subarray(0, 4)) !== "glTF") {
    return JSON.stringify(strippedDocument(JSON.parse(new TextDecoder().decode(bytes))));
  }
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const jsonLength = view.getUint32(12, true);
  const doc = strippedDocument(JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + jsonLength))));
  let json = new TextEncoder().encode(JSON.stringify(doc));
  const padded = new Uint8Array(json.length + ((4 - (json.length % 4)) % 4)).fill(0x20);
  padded.set(json);
  json = padded;
  const rest = bytes.subarray(20 + jsonLength);
  const out = new Uint8Array(20 + json.length + rest.length);
  const outView = new DataView(out.buffer);
  out.set(bytes.subarray(0, 12));
  outView.setUint32(8, out.length, true);
  outView.setUint32(12, json.length, true);
  outView.setUint32(16, 0x4e4f534a, true);
  out.set(json, 20);
  out.set(rest, 20 + json.length);
  return out.buffer;
}

async function main([file, animationText, timeText, which]) {
  await MeshoptDecoder.ready;
  const loader = new GLTFLoader().setMeshoptDecoder(MeshoptDecoder);
  const bytes = new Uint8Array(await readFile(file));
  const gltf = await loader.parseAsync(withoutTextures(bytes), path.dirname(path.resolve(file)) + "/");
  const scene = gltf.scene;
  const clip = gltf.animations[Number(animationText)];
  if (clip) {
    const mixer = new THREE.AnimationMixer(scene);
    mixer.clipAction(clip).play();
    mixer.setTime(Number(timeText));
  }
  scene.updateMatrixWorld(true);
  const associations = gltf.parser.associations;
  const found = [];
  scene.traverse((object) => {
    if (!(which === "all" ? object.isMesh : object.isSkinnedMesh)) return;
    const own = associations.get(object) || {};
    const node = own.nodes ?? (associations.get(object.parent) || {}).nodes;
    found.push({ object, node, primitive: own.primitives ?? 0 });
  });
  found.sort((a, b) => a.node - b.node || a.primitive - b.primitive);
  const positions = [];
  const vertex = new THREE.Vector3();
  for (const { object } of found) {
    if (object.isSkinnedMesh) object.skeleton.update();
    const count = object.geometry.attributes.position.count;
    for (let i = 0; i < count; i++) {
      object.getVertexPosition(i, vertex);
      vertex.applyMatrix4(object.matrixWorld);
      positions.push(vertex.x, vertex.y, vertex.z);
    }
  }
  const primitives = found.map(({ object, node, primitive }) => [node, primitive, object.geometry.attributes.position.count]);
  process.stdout.write(JSON.stringify({ primitives, positions }));
}

main(process.argv.slice(2)).catch((error) => {
  process.stderr.write(`${error.stack || error}\n`);
  process.exit(1);
});
