//! `rewardmux tls init DIR`: a certificate authority and a server certificate signed by it, the kind
//! every client accepts (rustls refuses a self-signed CA certificate as a server's own; grpcio takes
//! either). The learner serves `server.pem` + `server-key.pem`; clients pass `ca.pem` to `--tls-ca`.

use std::path::Path;

use anyhow::{Context, Result, bail};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};

/// Writes `ca.pem`, `ca-key.pem`, `server.pem` and `server-key.pem` into `dir` (which must not hold them
/// already), the server certificate valid for `names` (DNS names or IP addresses).
pub fn init(dir: &Path, names: &[String]) -> Result<()> {
    if names.is_empty() {
        bail!("give the learner's names (--name), e.g. localhost and its DNS name in the cluster");
    }
    let files = ["ca.pem", "ca-key.pem", "server.pem", "server-key.pem"];
    if let Some(existing) = files.iter().find(|f| dir.join(f).exists()) {
        bail!("{} already exists: choose another folder or remove it", dir.join(existing).display());
    }
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.distinguished_name.push(DnType::CommonName, "rewardmux CA");
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let ca_key = KeyPair::generate()?;
    let ca_cert = ca.self_signed(&ca_key)?;
    let mut server = CertificateParams::new(names.to_vec()).context("the --name values")?;
    server.is_ca = IsCa::ExplicitNoCa;
    server.distinguished_name.push(DnType::CommonName, names[0].clone());
    server.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
    server.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
    let server_key = KeyPair::generate()?;
    let server_cert = server.signed_by(&server_key, &Issuer::new(ca, &ca_key))?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let contents = [ca_cert.pem(), ca_key.serialize_pem(), server_cert.pem(), server_key.serialize_pem()];
    for (file, text) in files.iter().zip(contents) {
        std::fs::write(dir.join(file), text).with_context(|| format!("writing {}", dir.join(file).display()))?;
    }
    say!(
        "learner: --tls-cert {0}/server.pem --tls-key {0}/server-key.pem; clients: --tls-ca {0}/ca.pem (names: {1})",
        dir.display(),
        names.join(", ")
    );
    Ok(())
}
