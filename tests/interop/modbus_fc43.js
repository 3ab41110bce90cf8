// Read device identification (function 43/14) with modbus-serial's TCP client.
// Arguments: host port unit readDeviceIdCode objectId. Output: JSON {conformityLevel, data}.
"use strict";
const ModbusRTU = require("modbus-serial");

async function main() {
    const [host, port, unit, code, object] = process.argv.slice(2);
    const client = new ModbusRTU();
    client.setTimeout(5000);
    await client.connectTCP(host, { port: Number(port) });
    client.setID(Number(unit));
    try {
        const reply = await client.readDeviceIdentification(Number(code), Number(object));
        process.stdout.write(JSON.stringify(reply) + "\n");
    } finally {
        client.close(() => {});
    }
}

main().catch((error) => { console.error(String(error)); process.exit(1); });
