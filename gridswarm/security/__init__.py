"""Security of a run: message authentication (HMAC) and transport authentication (usrpwd, TLS)."""
