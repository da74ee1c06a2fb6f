//! Who a process is on a secured fleet: the common name of its TLS certificate. The router's
//! access control keys its rules on these names (`robot-<id>`, `op-<name>`, `router-<name>`),
//! so an agent or operator whose certificate names someone else is refused before it starts.

use std::path::{Path, PathBuf};
use thiserror::Error;

/// The common-name prefix of a robot's certificate: `robot-r1` is robot r1.
pub const ROBOT_PREFIX: &str = "robot-";
/// The common-name prefix of an operator's certificate: `op-alice` is operator alice.
pub const OPERATOR_PREFIX: &str = "op-";
/// The common-name prefix of a router's certificate.
pub const ROUTER_PREFIX: &str = "router-";

/// Why a certificate does not say who this process is.
#[derive(Debug, Error)]
pub enum IdentityError {
    /// The file cannot be read.
    #[error("cannot read certificate {path}: {detail}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The OS's message.
        detail: String,
    },
    /// Not a PEM X.509 certificate.
    #[error("{path} is not a PEM X.509 certificate: {detail}")]
    NotACertificate {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        detail: String,
    },
    /// No common name in the subject.
    #[error("certificate {path} has no common name (CN): the router's access control names peers by it")]
    NoCommonName {
        /// The file.
        path: PathBuf,
    },
    /// Outside its validity period now.
    #[error("certificate {path} ({name}) is not valid now: valid from {not_before} to {not_after}")]
    NotValidNow {
        /// The file.
        path: PathBuf,
        /// Its common name.
        name: String,
        /// Start of validity (RFC 2822).
        not_before: String,
        /// End of validity (RFC 2822).
        not_after: String,
    },
    /// It names another robot or operator than this process is meant to be.
    #[error("certificate {path} names {found:?}, but this process is {expected:?}: use that one's certificate")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The common name it should have.
        expected: String,
        /// The common name it has.
        found: String,
    },
    /// It is not an operator's certificate (`op-<name>`).
    #[error("certificate {path} names {found:?}, not an operator (op-<name>)")]
    NotAnOperator {
        /// The file.
        path: PathBuf,
        /// The common name it has.
        found: String,
    },
}

/// The common name of the first certificate in the PEM file at `path`, checked to be valid now.
pub fn certificate_name(path: &Path) -> Result<String, IdentityError> {
    let bytes =
        std::fs::read(path).map_err(|e| IdentityError::Unreadable { path: path.into(), detail: e.to_string() })?;
    let not_cert = |detail: String| IdentityError::NotACertificate { path: path.into(), detail };
    let (_, pem) = x509_parser::pem::parse_x509_pem(&bytes).map_err(|e| not_cert(e.to_string()))?;
    let cert = pem.parse_x509().map_err(|e| not_cert(e.to_string()))?;
    let name = cert
        .subject()
        .iter_common_name()
        .next()
        .and_then(|cn| cn.as_str().ok())
        .map(str::to_owned)
        .ok_or_else(|| IdentityError::NoCommonName { path: path.into() })?;
    let validity = cert.validity();
    if !validity.is_valid() {
        return Err(IdentityError::NotValidNow {
            path: path.into(),
            name,
            not_before: validity.not_before.to_rfc2822().unwrap_or_else(|e| e),
            not_after: validity.not_after.to_rfc2822().unwrap_or_else(|e| e),
        });
    }
    Ok(name)
}

/// Checks that the certificate at `path` is robot `robot_id`'s (`robot-<id>`).
pub fn check_robot_certificate(path: &Path, robot_id: &str) -> Result<(), IdentityError> {
    let found = certificate_name(path)?;
    let expected = format!("{ROBOT_PREFIX}{robot_id}");
    if found != expected {
        return Err(IdentityError::Mismatch { path: path.into(), expected, found });
    }
    Ok(())
}

/// The operator name in the certificate at `path` (`op-<name>` gives `<name>`).
pub fn operator_of_certificate(path: &Path) -> Result<String, IdentityError> {
    let found = certificate_name(path)?;
    match found.strip_prefix(OPERATOR_PREFIX) {
        Some(name) if !name.is_empty() => Ok(name.to_string()),
        _ => Err(IdentityError::NotAnOperator { path: path.into(), found }),
    }
}
