from tests.services.conftest import stack  # noqa: F401 - the real router fixture
