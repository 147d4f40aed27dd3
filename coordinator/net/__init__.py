"""Real network effects: Linux namespaces, veth, nftables loss and a delaying relay (``--net real``)."""
