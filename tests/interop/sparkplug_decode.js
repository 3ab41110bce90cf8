// Decode Sparkplug B messages with Eclipse Tahu's JavaScript codec (npm sparkplug-payload).
// Input file: one message a line, "<topic> <payload as hex>" (mosquitto_sub -F "%t %x").
// Output: one JSON line per message, {topic, payload}, 64-bit integers as numbers.
"use strict";
const fs = require("fs");
const sparkplug = require("sparkplug-payload").get("spBv1.0");

function plain(value) {
    if (value === null || value === undefined) return value;
    if (typeof value === "object" && typeof value.toNumber === "function" && "low" in value) {
        return value.toNumber();  // a Long
    }
    if (Buffer.isBuffer(value) || value instanceof Uint8Array) return Buffer.from(value).toString("hex");
    if (Array.isArray(value)) return value.map(plain);
    if (typeof value === "object") {
        return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
    }
    return value;
}

for (const line of fs.readFileSync(process.argv[2], "utf8").split("\n")) {
    const space = line.indexOf(" ");
    if (space < 0 || !line.startsWith("spBv1.0/")) continue;
    const topic = line.slice(0, space);
    const payload = sparkplug.decodePayload(Buffer.from(line.slice(space + 1), "hex"));
    process.stdout.write(JSON.stringify({ topic, payload: plain(payload) }) + "\n");
}
