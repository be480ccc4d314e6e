backend: mlflow        # pip install mlflow
