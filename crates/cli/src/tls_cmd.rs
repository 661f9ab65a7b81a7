//! `rewardmux tls init DIR`: a certificate authority and a server certificate signed by it, the kind
//! every client accepts (rustls refuses a self-signed CA certificate as a server's own; grpcio takes
//! either). The learner serves `server.pem` + `server-key.pem`; clients pass `ca.pem` to `--tls-ca`.

use std::io::Write as _;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

use anyhow::{Context, Result, bail};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};

/// Writes `ca.pem`, `ca-key.pem`, `server.pem` and `server-key.pem` into `dir` (which must not hold them
/// already), the server certificate valid for `names` (DNS names or IP addresses), both certificates
/// for `days` days from now. The keys are created exclusively (never through an existing file or
/// symlink) with mode 0600.
pub fn init(dir: &Path, names: &[String], days: u32) -> Result<()> {
    if names.is_empty() {
        bail!("give the learner's names (--name), e.g. localhost and its DNS name in the cluster");
    }
    if days == 0 {
        bail!("--days must be at least 1");
    }
    // A few minutes back, for clocks a little behind this one.
    let now = time::OffsetDateTime::now_utc();
    let (not_before, not_after) = (now - time::Duration::minutes(5), now + time::Duration::days(i64::from(days)));
    let files = ["ca.pem", "ca-key.pem", "server.pem", "server-key.pem"];
    if let Some(existing) = files.iter().find(|f| dir.join(f).exists()) {
        bail!("{} already exists: choose another folder or remove it", dir.join(existing).display());
    }
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.distinguished_name.push(DnType::CommonName, "rewardmux CA");
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    (ca.not_before, ca.not_after) = (not_before, not_after);
    let ca_key = KeyPair::generate()?;
    let ca_cert = ca.self_signed(&ca_key)?;
    let mut server = CertificateParams::new(names.to_vec()).context("the --name values")?;
    server.is_ca = IsCa::ExplicitNoCa;
    server.distinguished_name.push(DnType::CommonName, names[0].clone());
    server.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
    server.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
    (server.not_before, server.not_after) = (not_before, not_after);
    let server_key = KeyPair::generate()?;
    let server_cert = server.signed_by(&server_key, &Issuer::new(ca, &ca_key))?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let contents = [ca_cert.pem(), ca_key.serialize_pem(), server_cert.pem(), server_key.serialize_pem()];
    for (file, text) in files.iter().zip(contents) {
        let mode = if file.ends_with("-key.pem") { 0o600 } else { 0o644 };
        write_new(&dir.join(file), text.as_bytes(), mode)?;
    }
    say!(
        "learner: --tls-cert {0}/server.pem --tls-key {0}/server-key.pem; clients: --tls-ca {0}/ca.pem (names: {1}; \
         valid {days} days)",
        dir.display(),
        names.join(", ")
    );
    Ok(())
}

/// Creates `path` with `mode`, refusing one that exists (a file or a symlink planted there).
fn write_new(path: &Path, contents: &[u8], mode: u32) -> Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    file.write_all(contents).with_context(|| format!("writing {}", path.display()))
}
