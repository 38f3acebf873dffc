//! The per-run certificates of Zenoh's mutual TLS (`--transport zenoh`, unless `--insecure`).
//!
//! Each run draws two fresh CAs (ECDSA P-256, with `rcgen`), which live only in this
//! process's memory and die with it:
//! - the **coordinator CA** signs one certificate, the coordinator's (CN
//!   `localgames-coordinator`, server authentication). Agents trust this CA alone, so they
//!   reach only their own run's coordinator; a robot's certificate cannot act as the server,
//!   because the agents' CA is not theirs.
//! - the **agents CA** signs one certificate per robot (CN `robot-<j>`, client
//!   authentication). The coordinator's router requires a client certificate of this CA
//!   (`enable_mtls`), so a process without one of this run's robot certificates cannot even
//!   open a session.
//!
//! Agents do not check the server's name (`verify_name_on_connect: false`): the coordinator
//! may be reached under any address (a wildcard listen, NAT), and the trusted root, made for
//! this run and signing one certificate, already names it. Each agent gets its certificate
//! and key with its robot key ([`messages::auth::Credentials`]), over the channel that used to
//! carry the secret (its stdin, or an owner-only file for agents on other hosts).

use anyhow::{Context, Result};
use messages::RunId;
use messages::auth::TlsIdentity;
use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DistinguishedName, DnType,
    ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose,
};

/// The run's TLS identities: the coordinator's and one per robot.
pub struct RunPki {
    /// The coordinator's identity (its CA field is the agents CA, which it trusts).
    pub coordinator: TlsIdentity,
    /// Robot `j`'s identity at index `j` (CA field: the coordinator CA).
    pub agents: Vec<TlsIdentity>,
}

impl std::fmt::Debug for RunPki {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunPki")
            .field("agents", &self.agents.len())
            .finish_non_exhaustive()
    }
}

fn ca(common_name: String) -> Result<CertifiedIssuer<'static, KeyPair>> {
    let mut params = CertificateParams::default();
    params.distinguished_name = name(common_name);
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let key = KeyPair::generate().context("generating a CA key")?;
    CertifiedIssuer::self_signed(params, key).context("signing a CA certificate")
}

fn name(common_name: String) -> DistinguishedName {
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, common_name);
    dn
}

/// A leaf certificate of `issuer` for `common_name` and `usage`.
fn leaf(
    issuer: &CertifiedIssuer<'static, KeyPair>,
    common_name: String,
    usage: ExtendedKeyUsagePurpose,
    ca_pem: &str,
) -> Result<TlsIdentity> {
    // The subject alternative names are not checked (see the module docs); rustls needs a
    // well-formed one.
    let mut params =
        CertificateParams::new(vec!["localhost".to_owned()]).context("certificate names")?;
    params.distinguished_name = name(common_name);
    params.extended_key_usages = vec![usage];
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    let key = KeyPair::generate().context("generating a key")?;
    let cert = params
        .signed_by(&key, issuer)
        .context("signing a certificate")?;
    Ok(TlsIdentity {
        ca_pem: ca_pem.to_owned(),
        cert_pem: cert.pem(),
        key_pem: key.serialize_pem(),
    })
}

impl RunPki {
    /// Fresh CAs and certificates for run `run` of `n` robots.
    pub fn create(run: &RunId, n: usize) -> Result<Self> {
        let coordinator_ca = ca(format!("localgames {run} coordinator CA"))?;
        let agents_ca = ca(format!("localgames {run} agents CA"))?;
        let coordinator = leaf(
            &coordinator_ca,
            "localgames-coordinator".to_owned(),
            ExtendedKeyUsagePurpose::ServerAuth,
            &agents_ca.pem(),
        )?;
        let coordinator_ca_pem = coordinator_ca.pem();
        let agents = (0..n)
            .map(|j| {
                leaf(
                    &agents_ca,
                    robot_common_name(j as u32),
                    ExtendedKeyUsagePurpose::ClientAuth,
                    &coordinator_ca_pem,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            coordinator,
            agents,
        })
    }
}

/// The common name of robot `j`'s certificate (the subject of the access-control rules).
pub fn robot_common_name(j: u32) -> String {
    format!("robot-{j}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_robot_gets_its_own_certificate_under_the_other_ca() -> Result<()> {
        let run = RunId::new("pki-test")?;
        let pki = RunPki::create(&run, 3)?;
        assert_eq!(pki.agents.len(), 3);
        let certs: std::collections::HashSet<_> =
            pki.agents.iter().map(|a| a.cert_pem.clone()).collect();
        assert_eq!(certs.len(), 3, "distinct certificates");
        // Agents trust the coordinator CA, the coordinator the agents CA: not the same CA.
        assert_ne!(pki.agents[0].ca_pem, pki.coordinator.ca_pem);
        assert!(pki.agents.iter().all(|a| a.ca_pem == pki.agents[0].ca_pem));
        for id in pki.agents.iter().chain([&pki.coordinator]) {
            assert!(id.cert_pem.starts_with("-----BEGIN CERTIFICATE-----"));
            assert!(id.key_pem.starts_with("-----BEGIN PRIVATE KEY-----"));
        }
        // A second run has other CAs.
        let other = RunPki::create(&run, 1)?;
        assert_ne!(other.agents[0].ca_pem, pki.agents[0].ca_pem);
        Ok(())
    }
}
