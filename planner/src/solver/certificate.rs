//! Second-order certificate.
