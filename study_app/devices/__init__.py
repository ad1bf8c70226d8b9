"""Pairing of device pages (tablets, remote controllers, cameras) to a study's participant.

models      DevicePairing: one row per device page, its short-lived code and its token's hash
service     create a pairing, pair it to a participant (audited, one `device.paired` event), resolve a
            token, revoke
exceptions  PairingError and its kinds
router      the console's pairing endpoints of the remote and camera pages (the tablet's are on the
            questionnaire console page, whose errors they render)
"""
