"""Shared test configuration."""


def pytest_configure(config):
    # scikit-fem >= 10 warns on every `DiscreteField.value` access, which the package uses in
    # forms.quad_state; it is noise for these tests (and reported to the lead).
    config.addinivalue_line("filterwarnings",
                            "ignore:Writing 'u.value' is unnecessary:DeprecationWarning")
