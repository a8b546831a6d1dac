// Prints the Khronos glTF validator's JSON report of one .glb/.gltf file: node validate.mjs FILE
import { readFile } from "node:fs/promises";
import validator from "gltf-validator";

const path = process.argv[2];
const data = await readFile(path);
const report = await validator.validateBytes(new Uint8Array(data), { maxIssues: 1000, uri: path });
process.stdout.write(JSON.stringify(report));
