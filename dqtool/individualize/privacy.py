"""Identifying data kept out of measurement files and cohorts: keys that name a person (``name``,
``date_of_birth``, ``email``, ``mrn`` ... in any case, with ``-``, ``_``, space or nothing between the words) and
subject codes that look like an e-mail address, a date or a phone number."""

from __future__ import annotations

import re

IDENTIFYING_KEYS = frozenset(
    re.sub(r"[^a-z0-9]", "", key)
    for key in (
        "name",
        "first_name",
        "last_name",
        "surname",
        "forename",
        "given_name",
        "family_name",
        "full_name",
        "middle_name",
        "maiden_name",
        "patient_name",
        "initials",
        "birth_date",
        "date_of_birth",
        "dob",
        "birthday",
        "birthdate",
        "birth_place",
        "place_of_birth",
        "address",
        "street",
        "street_address",
        "home_address",
        "postcode",
        "post_code",
        "postal_code",
        "zip",
        "zip_code",
        "phone",
        "phone_number",
        "telephone",
        "telephone_number",
        "mobile",
        "mobile_number",
        "cell_phone",
        "fax",
        "email",
        "email_address",
        "e_mail",
        "mrn",
        "medical_record_number",
        "record_number",
        "hospital_number",
        "patient_id",
        "patient_number",
        "insurance_number",
        "insurance_id",
        "policy_number",
        "ssn",
        "social_security_number",
        "nhs_number",
        "national_id",
        "passport_number",
    )
)
IDENTIFYING_PREFIXES = ("patient", "subject", "client", "person")
EMAIL_LIKE = re.compile(r"[^@\s]+@[^@\s]+")
DATE_LIKE = re.compile(r"(?<!\d)(?:\d{4}[-/.]\d{1,2}[-/.]\d{1,2}|\d{1,2}[-/.]\d{1,2}[-/.]\d{2,4})(?!\d)")
PHONE_LIKE = re.compile(r"\+?[\d\s().-]{7,}")


def is_identifying(key: str) -> bool:
    """Whether a key names identifying data (``Date of Birth``, ``patient-name``, ``EMAIL``, ``mrn`` ...)."""
    folded = re.sub(r"[^a-z0-9]", "", key.lower())
    if folded in IDENTIFYING_KEYS:
        return True
    return any(folded.startswith(p) and folded[len(p) :] in IDENTIFYING_KEYS for p in IDENTIFYING_PREFIXES)


def subject_looks_identifying(subject: str) -> str | None:
    """ "an e-mail address", "a date" or "a phone number" when the subject code looks like one, else None."""
    text = subject.strip()
    if EMAIL_LIKE.search(text):
        return "an e-mail address"
    if DATE_LIKE.search(text):
        return "a date"
    if PHONE_LIKE.fullmatch(text) and sum(c.isdigit() for c in text) >= 7:
        return "a phone number"
    return None
