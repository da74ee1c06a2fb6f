//! The secure fleet's certificates, made fresh for each test (never committed): a CA, a
//! router for 127.0.0.1, robots `robot-<id>`, operators `op-<name>`, a leaf signed by a rogue
//! CA and an expired leaf, as PEM files in one folder.

use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair,
    KeyUsagePurpose, SanType,
};
use std::path::{Path, PathBuf};
use time::{Duration, OffsetDateTime};

/// A certificate and its key on disk.
#[derive(Debug, Clone)]
pub struct Leaf {
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// A CA in a folder, which signs leaves into it.
pub struct Pki {
    pub dir: PathBuf,
    /// The CA certificate every peer trusts.
    pub ca: PathBuf,
    issuer: CertifiedIssuer<'static, KeyPair>,
}

fn ca_issuer(name: &str) -> CertifiedIssuer<'static, KeyPair> {
    let mut p = CertificateParams::new(Vec::<String>::new()).expect("CA params");
    p.distinguished_name.push(DnType::CommonName, name);
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    CertifiedIssuer::self_signed(p, KeyPair::generate().expect("CA key")).expect("self-signed CA")
}

impl Pki {
    /// A new CA named `name`, writing into `dir` (created).
    pub fn new(dir: &Path, name: &str) -> Pki {
        std::fs::create_dir_all(dir).expect("PKI folder");
        let issuer = ca_issuer(name);
        let ca = dir.join(format!("{name}.pem"));
        std::fs::write(&ca, issuer.pem()).expect("write the CA");
        Pki { dir: dir.to_path_buf(), ca, issuer }
    }

    /// A leaf with common name `cn`, for 127.0.0.1 and localhost, valid from a day ago for a
    /// year (or, `expired`, for a day that ended an hour ago).
    pub fn leaf(&self, cn: &str, expired: bool) -> Leaf {
        let mut p = CertificateParams::new(vec!["localhost".to_string()]).expect("leaf params");
        p.subject_alt_names.push(SanType::IpAddress(std::net::IpAddr::from([127, 0, 0, 1])));
        p.distinguished_name.push(DnType::CommonName, cn);
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        let now = OffsetDateTime::now_utc();
        (p.not_before, p.not_after) = if expired {
            (now - Duration::days(2), now - Duration::hours(1))
        } else {
            (now - Duration::days(1), now + Duration::days(365))
        };
        let key = KeyPair::generate().expect("leaf key");
        let cert = p.signed_by(&key, &self.issuer).expect("sign the leaf");
        let tag = if expired { format!("{cn}-expired") } else { cn.to_string() };
        let leaf = Leaf { cert: self.dir.join(format!("{tag}.pem")), key: self.dir.join(format!("{tag}.key")) };
        std::fs::write(&leaf.cert, cert.pem()).expect("write the leaf");
        std::fs::write(&leaf.key, key.serialize_pem()).expect("write the key");
        leaf
    }
}
