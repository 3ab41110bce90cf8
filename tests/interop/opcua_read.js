// Browse and read the appliance's OPC UA server with node-opcua's client, and call a method:
// Basic256Sha256 SignAndEncrypt, the client's certificate as its identity (X509 token).
// Argument: a JSON object {endpoint, applicationUri, cert (PEM), certDer, key (PEM), serverCert,
// pkiFolder, namespace,
// site, variables: ["block/name", ...], method: {object, name, value}}.
// Output: JSON {variables: {path: {value, typeDefinition, properties: {name: value}}}, method}.
"use strict";
const fs = require("fs");
const opcua = require("node-opcua-client");
const { OPCUACertificateManager } = require("node-opcua-certificate-manager");

const STANDARD = ["EURange", "EngineeringUnits", "EnumStrings"];

function plain(value) {
    if (value === null || value === undefined) return value;
    if (Array.isArray(value) || ArrayBuffer.isView(value)) return Array.from(value, plain);
    if (typeof value === "object" && typeof value.toJSON === "function") return value.toJSON();
    return value;
}

async function typeDefinition(session, nodeId) {
    const result = await session.browse({
        nodeId, referenceTypeId: "HasTypeDefinition", browseDirection: opcua.BrowseDirection.Forward,
        includeSubtypes: true, resultMask: 63,
    });
    return result.references.map((r) => r.nodeId.toString());
}

async function properties(session, nodeId) {
    const found = {};
    for (const name of STANDARD) {  // looked up as clients do: by the namespace 0 browse name
        const path = opcua.makeBrowsePath(nodeId, `.0:${name}`);
        const target = await session.translateBrowsePath(path);
        if (!target.statusCode.isGood() || !target.targets || !target.targets.length) continue;
        found[name] = plain((await session.read({ nodeId: target.targets[0].targetId })).value.value);
    }
    const children = await session.browse({
        nodeId, referenceTypeId: "HasProperty", browseDirection: opcua.BrowseDirection.Forward,
        includeSubtypes: true, resultMask: 63,
    });
    found.browseNames = children.references.map((r) => r.browseName.toString());
    return found;
}

async function main() {
    const job = JSON.parse(process.argv[2]);
    const manager = new OPCUACertificateManager({
        rootFolder: job.pkiFolder, automaticallyAcceptUnknownCertificate: false,
    });
    await manager.initialize();
    await manager.trustCertificate(fs.readFileSync(job.serverCert));
    const client = opcua.OPCUAClient.create({
        applicationName: "fieldsense-interop", applicationUri: job.applicationUri,
        securityMode: opcua.MessageSecurityMode.SignAndEncrypt,
        securityPolicy: opcua.SecurityPolicy.Basic256Sha256,
        certificateFile: job.cert, privateKeyFile: job.key, clientCertificateManager: manager,
        endpointMustExist: false, connectionStrategy: { maxRetry: 1, initialDelay: 200 },
    });
    await client.connect(job.endpoint);
    const session = await client.createSession({
        type: opcua.UserTokenType.Certificate, certificateData: fs.readFileSync(job.certDer),
        privateKey: fs.readFileSync(job.key, "utf8"),
    });
    try {
        const ns = (await session.readNamespaceArray()).indexOf(job.namespace);
        const out = { namespaceIndex: ns, variables: {}, method: null };
        for (const path of job.variables) {
            const nodeId = `ns=${ns};s=${path}`;
            const dataValue = await session.read({ nodeId });
            const dataType = await session.read({ nodeId, attributeId: opcua.AttributeIds.DataType });
            out.variables[path] = {
                value: plain(dataValue.value.value), status: dataValue.statusCode.name,
                dataType: dataType.value.value.toString(),
                typeDefinition: await typeDefinition(session, nodeId),
                properties: await properties(session, nodeId),
            };
        }
        if (job.method) {
            const result = await session.call({
                objectId: `ns=${ns};s=${job.method.object}`,
                methodId: `ns=${ns};s=${job.method.name}`,
                inputArguments: [{ dataType: opcua.DataType.Int32, value: job.method.value }],
            });
            out.method = result.statusCode.name;
        }
        process.stdout.write(JSON.stringify(out) + "\n");
    } finally {
        await session.close();
        await client.disconnect();
    }
}

main().catch((error) => { console.error(error && error.stack ? error.stack : String(error)); process.exit(1); });
